"""asanet._validation: the package's shared input checks and their messages."""

import math

import numpy as np
import pytest
import torch

from asanet._validation import (
    check_integer,
    check_min_image_size,
    check_real,
    check_same_device_and_dtype,
    check_shape,
    check_size,
    check_tensor,
    describe,
    format_shape,
)


def test_describe_and_format_shape():
    assert describe(torch.zeros(2, 3)) == "shape (2, 3), dtype torch.float32, device cpu"
    assert describe(np.zeros((4,))) == "shape (4,)"
    assert format_shape((6,)) == "(6,)" and format_shape((None, 3)) == "(*, 3)"
    assert format_shape((..., 3, "H", "W")) == "(..., 3, H, W)"


def test_check_shape_patterns():
    assert check_shape("x", np.zeros((5, 3)), [(3,), (None, 3)]) == 1
    assert check_shape("x", torch.zeros(2, 7, 3, 4, 4), (..., 4, 4)) == 0
    assert check_shape("x", torch.zeros(3), (..., 3)) == 0
    with pytest.raises(ValueError, match=r"^x must have shape \(\.\.\., 3, H, W\) \(RGB\), got shape \(4, 4\), dtype"):
        check_shape("x", torch.zeros(4, 4), (..., 3, "H", "W"), "(RGB)")
    with pytest.raises(ValueError, match=r"^K must have shape \(3, 3\) or \(\*, 3, 3\), got shape \(2, 2\)$"):
        check_shape("K", np.zeros((2, 2)), [(3, 3), (None, 3, 3)])


def test_check_tensor():
    assert check_tensor("x", torch.zeros(1, 2), (2,), float32_or_float64=True, non_empty=True) is not None
    with pytest.raises(TypeError, match="^x must be a torch.Tensor, got list$"):
        check_tensor("x", [1.0])
    with pytest.raises(TypeError, match="^x must be float32 or float64, got torch.float16$"):
        check_tensor("x", torch.zeros(1, dtype=torch.float16), float32_or_float64=True)
    check_tensor("x", torch.zeros(1, dtype=torch.float16))  # any floating dtype by default
    with pytest.raises(TypeError, match="^x must be a floating-point torch.Tensor, got dtype torch.int64$"):
        check_tensor("x", torch.zeros(1, dtype=torch.int64))
    with pytest.raises(ValueError, match="^x must have 3 or 5 dimensions"):
        check_tensor("x", torch.zeros(1), (3, 5))
    with pytest.raises(ValueError, match="^x must not be empty"):
        check_tensor("x", torch.zeros(0, 2), non_empty=True)


def test_check_same_device_and_dtype():
    check_same_device_and_dtype([("a", torch.zeros(1)), ("b", None), ("c", torch.zeros(2))])
    with pytest.raises(TypeError, match="^c has dtype torch.float64 but a has torch.float32"):
        check_same_device_and_dtype([("a", torch.zeros(1)), ("c", torch.zeros(1, dtype=torch.float64))])
    with pytest.raises(ValueError, match="^c is on meta but a is on cpu"):
        check_same_device_and_dtype([("a", torch.zeros(1)), ("c", torch.zeros(1, device="meta"))])


def test_check_size():
    assert check_size("size", (640, 192)) == (640, 192)
    assert check_size("size", (np.int64(64), 32.0), minimum=2) == (64, 32)
    for bad in (5, (1, 2, 3), (True, 4), (4.5, 4), "64x32"):
        with pytest.raises(TypeError, match=r"^size must be a \(width, height\) pair of whole numbers"):
            check_size("size", bad)
    with pytest.raises(ValueError, match=r"^size must be a \(width, height\) with both at least 2, got \(1, 4\)$"):
        check_size("size", (1, 4), minimum=2)


def test_check_integer_and_check_real():
    assert check_integer("n", np.int32(3), 1) == 3
    with pytest.raises(TypeError, match="^n must be an int, got float$"):
        check_integer("n", 3.0)
    with pytest.raises(TypeError, match="^n must be an int, got bool$"):
        check_integer("n", True)
    with pytest.raises(ValueError, match="^n must be an int >= 1, got 0$"):
        check_integer("n", 0, 1)
    assert check_real("alpha", np.float32(0.5), 0, 1) == 0.5 and check_real("x", 3) == 3.0
    for value, low, high, low_open, high_open, message in [
        (1.5, 0, 1, False, False, r"alpha must be a finite number in \[0, 1\], got 1.5"),
        (1.0, 0, 1, False, True, r"alpha must be a finite number in \[0, 1\), got 1.0"),
        (0.0, 0, None, True, False, "alpha must be a positive finite number, got 0.0"),
        (-1.0, 0, None, False, False, "alpha must be a finite number >= 0, got -1.0"),
        (math.nan, None, None, False, False, "alpha must be a finite number, got nan"),
        (math.inf, 0, None, False, False, "alpha must be a finite number >= 0, got inf"),
    ]:
        with pytest.raises(ValueError, match=f"^{message}$"):
            check_real("alpha", value, low, high, low_open=low_open, high_open=high_open)
    with pytest.raises(TypeError, match="^alpha must be a finite number in \\[0, 1\\], got str$"):
        check_real("alpha", "0.5", 0, 1)


def test_an_operator_starts_every_message():
    op = "asanet.ssim"
    with pytest.raises(TypeError, match=r"^asanet\.ssim: x must be a torch\.Tensor, got list$"):
        check_tensor("x", [1.0], op=op)
    with pytest.raises(TypeError, match=r"^asanet\.ssim: x must be float32 or float64, got torch\.float16$"):
        check_tensor("x", torch.zeros(1, dtype=torch.float16), float32_or_float64=True, op=op)
    with pytest.raises(ValueError, match=r"^asanet\.ssim: x must not be empty, got shape \(0, 2\)"):
        check_tensor("x", torch.zeros(0, 2), non_empty=True, op=op)
    with pytest.raises(ValueError, match=r"^asanet\.ssim: y must have shape \(\*, 3\) \(like x\), got shape \(2, 4\)"):
        check_shape("y", torch.zeros(2, 4), (None, 3), "(like x)", op=op)
    with pytest.raises(ValueError, match=r"^asanet\.ssim: alpha must be a finite number in \[0, 1\], got 2$"):
        check_real("alpha", 2, 0, 1, op=op)
    with pytest.raises(ValueError, match=r"^asanet\.ssim: x must be at least 2x2 pixels \(H, W >= 2\), got shape"):
        check_min_image_size("x", torch.zeros(1, 3, 1, 5), op)
    check_min_image_size("x", torch.zeros(1, 3, 2, 2), op)
