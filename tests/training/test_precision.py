"""Mixed precision on a CPU: what `--mixed-precision auto` picks (and why), and that the bf16
paths (training step under autocast, deployed sampling) give the fp32 shapes and finite values."""

import json
import math

import pytest
import torch

import futureduet as fd
from futureduet.bench import peaks
from futureduet.training import trainer
from futureduet.training.config import TrainConfig

# Under bf16 autocast Wan's QK-RMSNorm gets bf16 input and an fp32 weight, so torch says it takes
# its unfused kernel (which computes in fp32: what we want there).
bf16_warning = pytest.mark.filterwarnings("ignore:Mismatch dtype between input and weight:UserWarning")


@pytest.mark.parametrize(("native", "preset", "want"), [
    ("amx", "tiny", "no"),  # tiny: bf16 measured slower even with AMX
    ("amx", "paper-libero", "bf16"),
    ("avx512_bf16", "paper-libero", "bf16"),
    (None, "paper-libero", "no"),  # emulated bf16 only costs conversions
])
def test_auto_precision_on_cpu(monkeypatch, native, preset, want):
    monkeypatch.setattr(peaks, "cpu_bf16_native", lambda: native)
    mp, why = trainer.resolve_precision("auto", fd.get_config(preset), cuda=False)
    assert mp == want and why.startswith("auto")
    assert trainer.resolve_precision("bf16", fd.get_config(preset), cuda=False) == ("bf16", "asked")


def test_cpu_bf16_detection_reads_the_flags(monkeypatch):
    monkeypatch.setattr(peaks, "cpu_flags", lambda: {"avx512f", "amx_bf16", "amx_tile"})
    assert peaks.cpu_bf16_native() == "amx"
    monkeypatch.setattr(peaks, "cpu_flags", lambda: {"avx2"})
    assert peaks.cpu_bf16_native() is None


@bf16_warning
def test_bf16_training_step_matches_fp32_shapes_and_is_finite():
    cfg = fd.get_config("tiny")
    torch.manual_seed(0)
    model = cfg.create_model()
    batch = cfg.fake_batch(2, seed=0)
    ref = model.compute_loss(batch, torch.Generator().manual_seed(1))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model.compute_loss(batch, torch.Generator().manual_seed(1))
    assert set(low) == set(ref)
    for k, v in low.items():
        assert v.shape == ref[k].shape and torch.isfinite(v)
        assert v.item() == pytest.approx(ref[k].item(), rel=0.05, abs=0.02), k
    low["total"].backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(g.dtype == torch.float32 and torch.isfinite(g).all() for g in grads)  # fp32 master grads


@bf16_warning
def test_bf16_deployed_sampling_agrees_with_fp32():
    cfg = fd.get_config("tiny")
    torch.manual_seed(0)
    model = cfg.create_model().deploy()
    obs = cfg.fake_observation(1)
    noise = torch.randn(1, cfg.horizon, cfg.action_dim)
    ref = model.sample_actions(obs, num_steps=4, noise=noise)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model.sample_actions(obs, num_steps=4, noise=noise)
    assert low.shape == ref.shape and torch.isfinite(low).all()
    assert (low.float() - ref).abs().max() < 0.05


@bf16_warning
def test_train_bf16_on_cpu_logs_finite_losses_and_says_its_precision(tmp_path, capsys):
    cfg = TrainConfig(model=fd.get_config("tiny"), out=str(tmp_path / "run"), steps=2, batch_size=2,
                      mixed_precision="bf16", progress=False, tensorboard=False, export_deployed=False)
    assert trainer.train(cfg) == 0
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2] and all(math.isfinite(r["total"]) for r in rows)
    assert "precision bf16 (asked)" in capsys.readouterr().err  # the run header
