"""asanet.ops._dispatch.dispatch: on the CPU the native op checks its inputs and the wrapper's checks
run only when it refuses them; elsewhere the checks come first."""

from __future__ import annotations

import pytest
import torch

from asanet import ops
from asanet.ops._dispatch import dispatch


class Calls:
    """Records which of dispatch's callables ran, in order."""

    def __init__(self, check_error=None, native_error=None):
        self.order = []
        self.check_error, self.native_error = check_error, native_error

    def check(self):
        self.order.append("check")
        if self.check_error is not None:
            raise self.check_error

    def native(self):
        self.order.append("native")
        if self.native_error is not None:
            raise self.native_error
        return "native"

    def reference(self):
        self.order.append("reference")
        return "reference"


def test_valid_cpu_inputs_skip_the_wrappers_checks():
    calls = Calls()
    assert dispatch((torch.zeros(2), None), calls.check, calls.native, calls.reference) == "native"
    assert calls.order == ["native"]


def test_a_refused_input_gets_the_wrappers_message():
    calls = Calls(check_error=ValueError("wrapper's message"), native_error=ValueError("op's message"))
    with pytest.raises(ValueError, match="wrapper's message"):
        dispatch((torch.zeros(2),), calls.check, calls.native, calls.reference)
    assert calls.order == ["native", "check"]


def test_an_error_the_checks_do_not_explain_is_raised_as_it_came():
    calls = Calls(native_error=RuntimeError("out of memory"))
    with pytest.raises(RuntimeError, match="out of memory"):
        dispatch((torch.zeros(2),), calls.check, calls.native, calls.reference)
    assert calls.order == ["native", "check"]


@pytest.mark.parametrize("second", [torch.zeros(2, device="meta"), [0.0, 1.0]])
def test_inputs_not_all_cpu_tensors_are_checked_first(second):
    calls = Calls()
    assert dispatch((torch.zeros(2), second), calls.check, calls.native, calls.reference) == "native"
    assert calls.order == ["check", "native"]


def test_a_meta_first_input_takes_the_reference_after_the_checks():
    calls = Calls()
    assert dispatch((torch.zeros(2, device="meta"),), calls.check, calls.native, calls.reference) == "reference"
    assert calls.order == ["check", "reference"]


def test_traced_calls_are_checked_first(monkeypatch):
    monkeypatch.setattr(torch.compiler, "is_compiling", lambda: True)
    calls = Calls()
    assert dispatch((torch.zeros(2),), calls.check, calls.native, calls.reference) == "native"
    assert calls.order == ["check", "native"]


def test_wrapper_and_direct_op_name_the_same_problem():
    """A bad shape through the wrapper (its checks, after the op refused) and through torch.ops
    (the C++ checks) give the same message."""
    pred, target = torch.rand(1, 3, 8, 8), torch.rand(1, 3, 8, 9)
    with pytest.raises(ValueError) as through_wrapper:
        ops.photometric_error(pred, target)
    with pytest.raises(ValueError) as direct:
        torch.ops.asanet.photometric_error(pred, target, 0.85)
    assert "target" in str(through_wrapper.value)
    assert str(through_wrapper.value) == str(direct.value)


def test_a_4x4_pose_passes_its_rows_and_other_shapes_are_refused():
    src, depth = torch.rand(1, 3, 4, 6), torch.full((1, 1, 4, 6), 5.0)
    K = torch.tensor([[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]])
    four_by_four = ops.inverse_warp(src, depth, K, torch.eye(4)[None]).warped
    three_by_four = ops.inverse_warp(src, depth, K, torch.eye(4)[None, :3]).warped
    assert torch.equal(four_by_four, three_by_four)
    expected = r"src_T_tgt must have shape \(1, 3, 4\) \(global \(B, 3, 4\) or \(B, 4, 4\)\), got shape \(1, 5, 4\)"
    with pytest.raises(ValueError, match=expected):
        ops.inverse_warp(src, depth, K, torch.zeros(1, 5, 4))
