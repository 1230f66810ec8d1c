"""The training step's numerics: fused Adam, and model.precision "bfloat16" (mixed precision)
and "auto" (bfloat16 where the device computes it natively)."""

import pytest
import torch
import yaml

from asanet.networks import system as system_module
from asanet.networks.system import DepthMotionSystem, has_native_bfloat16, resolve_precision
from asanet.train.checkpoint import CheckpointError, checkpoint_path
from asanet.train.config import OptimConfig, load_config
from asanet.train.trainer import Trainer, adam_optimizer
from train_testing import tiny_config


def frames(seed=0, batch=2, height=64, width=96):
    generator = torch.Generator().manual_seed(seed)
    return [torch.rand(batch, 3, height, width, generator=generator) for _ in range(3)]


def test_adam_is_fused_and_the_ego_motion_decoder_has_its_own_rate():
    system = DepthMotionSystem()
    config = OptimConfig(learning_rate=2e-4, ego_motion_lr_factor=3.0, motion_field_lr_factor=5.0)
    optimizer = adam_optimizer(system, config)
    assert optimizer.defaults["fused"] is True
    rates = [group["lr"] for group in optimizer.param_groups]
    assert rates == [2e-4, pytest.approx(6e-4), pytest.approx(1e-3)]
    decoder = {id(p) for p in system.motion_net.ego_motion_decoder.parameters()}
    assert {id(p) for p in optimizer.param_groups[1]["params"]} == decoder
    field = {id(p) for p in system.motion_net.motion_field_decoder.parameters()}
    assert {id(p) for p in optimizer.param_groups[2]["params"]} == field
    assert sum(len(group["params"]) for group in optimizer.param_groups) == len(list(system.parameters()))


def test_fused_adam_takes_the_steps_of_the_reference_implementation():
    """Also with contiguous gradients of channels-last weights, which torch's fused CPU Adam alone
    would apply scrambled (adam_optimizer's pre-step hook gives them the weights' layout)."""
    torch.manual_seed(0)
    system = DepthMotionSystem()
    reference_system = DepthMotionSystem()
    reference_system.load_state_dict(system.state_dict())
    settings = OptimConfig(learning_rate=1e-3, ego_motion_lr_factor=2.0)
    fused = adam_optimizer(system, settings)
    groups = adam_optimizer(reference_system, settings).param_groups
    plain = torch.optim.Adam([{"params": g["params"], "lr": g["lr"]} for g in groups], lr=1e-3, foreach=False)
    for module, optimizer in ((system, fused), (reference_system, plain)):
        for step in range(2):
            generator = torch.Generator().manual_seed(step)
            for parameter in module.parameters():
                parameter.grad = torch.randn(parameter.shape, generator=generator)
            optimizer.step()
    for (name, got), (_, want) in zip(system.named_parameters(), reference_system.named_parameters()):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7, msg=name)


@pytest.mark.parametrize("phase", [1, 3])
def test_bfloat16_networks_give_float32_outputs_close_to_the_float32_ones(phase):
    full = DepthMotionSystem(precision="float32").eval()
    mixed = DepthMotionSystem(precision="bfloat16").eval()
    mixed.load_state_dict(full.state_dict())
    with torch.no_grad():
        want, got = full(*frames(), phase), mixed(*frames(), phase)
    pairs = list(zip(want.target_disparities, got.target_disparities)) + list(zip(want.src_T_tgt, got.src_T_tgt))
    if phase == 3:
        pairs += list(zip(want.motion_residuals[0], got.motion_residuals[0]))
    for expected, actual in pairs:
        assert actual.dtype == torch.float32
        # bfloat16 keeps 8 bits of mantissa: agreement to a few per cent of the values' range.
        scale = float(expected.abs().max()) + 1e-6
        assert float((actual - expected).abs().max()) <= 0.05 * scale
    assert not any(torch.equal(e, a) for e, a in zip(want.target_disparities, got.target_disparities))


def test_bfloat16_training_step_reaches_every_trained_part_and_keeps_float32_weights(tiny_data, tmp_path):
    config = tiny_config(tiny_data, tmp_path / "run", model={"precision": "bfloat16"},
                         schedule={"phases": [1], "epochs_per_phase": [1]})
    trainer = Trainer(config)
    before = {name: p.detach().clone() for name, p in trainer.system.named_parameters()}
    trainer.run()
    for name, parameter in trainer.system.named_parameters():
        assert parameter.dtype == torch.float32, name
    changed = {name for name, p in trainer.system.named_parameters() if not torch.equal(before[name], p)}
    for prefix in ("depth_net.", "motion_net.encoder.", "motion_net.ego_motion_decoder."):
        assert any(name.startswith(prefix) for name in changed), prefix
    assert not any(name.startswith("motion_net.motion_field_decoder.") for name in changed)


def test_unknown_precision_is_refused_by_name(tiny_data, tmp_path):
    with pytest.raises(ValueError, match=r"model.precision must be one of \('float32', 'bfloat16', 'auto'\)"):
        Trainer(tiny_config(tiny_data, tmp_path / "run", model={"precision": "float16"}))
    with pytest.raises(ValueError, match=r"precision must be one of \('float32', 'bfloat16'\), got 'half'"):
        DepthMotionSystem(precision="half")


@pytest.mark.parametrize("native", [False, True])
def test_auto_precision_is_bfloat16_exactly_where_the_cpu_computes_it_natively(monkeypatch, native):
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        monkeypatch.setattr(torch.cpu, probe, lambda: native, raising=False)
    assert has_native_bfloat16(torch.device("cpu")) is native
    assert resolve_precision("auto", torch.device("cpu")) == ("bfloat16" if native else "float32")
    for given in ("float32", "bfloat16"):
        assert resolve_precision(given, torch.device("cpu")) == given
    assert load_config("small").model.precision == "auto"
    assert load_config(None).model.precision == "float32"  # the paper's set-up stays float32


def test_without_cuda_auto_resolves_to_float32_for_a_cuda_device(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_precision("auto", torch.device("cuda")) == "float32"


def test_an_auto_run_saves_the_precision_it_ran_and_resumes_only_where_it_resolves_alike(
    tiny_data, tmp_path, monkeypatch
):
    def cpu_has_native_bfloat16(native):
        monkeypatch.setattr(system_module, "has_native_bfloat16", lambda device: native)

    out = tmp_path / "run"
    config = tiny_config(tiny_data, out, model={"precision": "auto"}, schedule={"phases": [1], "epochs_per_phase": [2]},
                         logging={"checkpoint_every": 2})
    cpu_has_native_bfloat16(False)
    trainer = Trainer(config)
    assert trainer.system.precision == "float32" and trainer.config.model.precision == "float32"
    assert config.model.precision == "auto"  # the caller's configuration is left as given
    trainer.run()
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["model"]["precision"] == "float32"
    # The same "auto" configuration resumes where it resolves the same way ...
    Trainer(config, resume=checkpoint_path(out))
    # ... and is refused, naming the key, where it would switch to bfloat16 mid-run.
    cpu_has_native_bfloat16(True)
    with pytest.raises(CheckpointError, match="model.precision"):
        Trainer(config, resume=checkpoint_path(out))
