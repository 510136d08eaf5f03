"""Atomic checkpoint writes, the NaN/inf guard, Ctrl-C saving."""

import math
import os
import signal
import subprocess
import sys
import textwrap

import pytest
import torch
from training_helpers import train_args

from futureduet.training import checkpointing as ck
from futureduet.training.cli import main
from futureduet.training.faults import BadStepGuard, NonFiniteLoss
from futureduet.training.observe import read_metrics


@pytest.mark.slow
def test_killed_checkpoint_write_keeps_previous(tmp_path):
    run = tmp_path / "r"
    assert main(train_args(run, "--steps", 4, "--stop-at", 2, "--save-every", 2)) == 0
    root = run / "checkpoints"
    before = {p.name: p.stat().st_size for p in (root / "step_00000002").iterdir()}
    # A second process resumes, and is SIGKILLed inside its step-4 write, just before the rename.
    script = textwrap.dedent(f"""
        import os, signal, torch
        torch.set_num_threads(1)
        from futureduet.training import checkpointing as ck
        real = ck.write_checkpoint
        def killed(*a, **k):
            k["_before_rename"] = lambda stage: os.kill(os.getpid(), signal.SIGKILL)
            return real(*a, **k)
        ck.write_checkpoint = killed
        from futureduet.training.cli import main
        main({train_args(run, "--steps", 4, "--save-every", 2, "--resume")!r})
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, check=False, timeout=240)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert [s for s, _ in ck.list_checkpoints(root)] == [2]  # the half-written step 4 is not a checkpoint
    assert any(p.name.startswith(".tmp-") for p in root.iterdir())  # it was really mid-write
    assert {p.name: p.stat().st_size for p in (root / "step_00000002").iterdir()} == before
    ck.read_checkpoint(root / "step_00000002")
    ck.clean_stale(root)  # what the next run does first
    assert not any(p.name.startswith(".tmp-") for p in root.iterdir())


def test_guard_names_the_term_and_stops():
    g = BadStepGuard(max_bad=2)
    assert g.check(1, {"act": 1.0, "rgb": 2.0})
    assert not g.check(2, {"act": 1.0, "rgb": math.nan})
    assert "rgb=nan" in g.last_message
    assert g.check(3, {"act": 1.0})  # a good step resets the count
    assert not g.check(4, {"wrist": math.inf})
    with pytest.raises(NonFiniteLoss, match="wrist"):
        g.check(5, {"wrist": math.inf})


def test_guard_counts_a_step_once_whatever_made_it_bad():
    g = BadStepGuard(max_bad=3)
    # finite losses, then a NaN gradient norm in the same step: one bad step, not a reset streak
    for step in (1, 2):
        losses = g.non_finite({"act": 1.0, "rgb": 2.0})
        assert not losses
        assert not g.record(step, {**losses, **g.non_finite({"grad_norm": math.nan})})
        assert g.consecutive == step and g.total == step
    assert "non-finite gradient in grad_norm=nan" in g.last_message
    with pytest.raises(NonFiniteLoss, match="3 bad steps in a row"):
        g.record(3, {"grad_norm": math.nan})


def test_nan_gradient_run_stops_and_reports_skips(tmp_path, monkeypatch, capsys):
    """Finite losses with NaN gradients (the focal-loss defect) must stop the run, not skip forever."""
    import json

    from futureduet.models.futureduet import FutureDuet

    real = FutureDuet.compute_loss
    calls = {"n": 0}

    def poisoned(self, batch, generator=None):
        out = real(self, batch, generator)
        calls["n"] += 1
        if calls["n"] == 2 or calls["n"] > 3:  # step 2 and steps 4.. back-propagate a NaN, loss stays finite
            nan_grad = (out["total"] * 0.0).clamp_min(0.0).pow(0.75)  # 0 ** 0.75: infinite slope, NaN grad
            out["total"] = out["total"] + nan_grad
        return out

    monkeypatch.setattr(FutureDuet, "compute_loss", poisoned)
    run = tmp_path / "r"
    assert main(train_args(run, "--steps", 20, "--save-every", 1, "--max-bad-steps", 3)) == 3
    err = capsys.readouterr().err
    assert "non-finite gradient in grad_norm=nan" in err and "Stopping" in err
    assert [s for s, _ in ck.list_checkpoints(run / "checkpoints")][-1] == 3
    rows = read_metrics(run)
    assert [r["step"] for r in rows] == [1, 3]
    assert rows[-1]["skipped_steps"] == 1 and rows[-1]["skipped_share"] == pytest.approx(1 / 3)
    state = json.loads((run / "checkpoints" / "step_00000003" / "trainer_state.json").read_text())
    assert state["bad_steps_total"] == 1


def test_nan_run_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    from futureduet.models.futureduet import FutureDuet

    real = FutureDuet.compute_loss
    calls = {"n": 0}

    def poisoned(self, batch, generator=None):
        out = real(self, batch, generator)
        calls["n"] += 1
        if calls["n"] > 2:  # steps 3.. produce a NaN skeleton loss
            out["skeleton"] = out["skeleton"] * math.nan
            out["total"] = out["total"] + out["skeleton"]
        return out

    monkeypatch.setattr(FutureDuet, "compute_loss", poisoned)
    run = tmp_path / "r"
    assert main(train_args(run, "--steps", 10, "--save-every", 2, "--max-bad-steps", 3)) == 3
    err = capsys.readouterr().err
    assert "non-finite loss in" in err and "skeleton=nan" in err and "Stopping" in err
    assert [s for s, _ in ck.list_checkpoints(run / "checkpoints")] == [2]
    w = ck.read_checkpoint(run / "checkpoints" / "step_00000002")["model"]
    assert all(torch.isfinite(v).all() for v in w.values())
    assert [r["step"] for r in read_metrics(run)] == [1, 2]


@pytest.mark.slow
def test_sigint_saves_a_checkpoint(tmp_path):
    run = tmp_path / "r"
    script = textwrap.dedent(f"""
        import os, signal, torch
        torch.set_num_threads(1)
        from futureduet.models.futureduet import FutureDuet
        real = FutureDuet.compute_loss
        n = [0]
        def loss(self, batch, generator=None):
            n[0] += 1
            if n[0] == 3:
                os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C during step 3
            return real(self, batch, generator)
        FutureDuet.compute_loss = loss
        from futureduet.training.cli import main
        raise SystemExit(main({train_args(run, "--steps", 50, "--save-every", 100)!r}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, check=False, timeout=240,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.returncode == 130, proc.stderr.decode()[-2000:]
    assert [s for s, _ in ck.list_checkpoints(run / "checkpoints")] == [3]
    assert b"--resume" in proc.stderr


def test_read_metrics_drops_a_cut_last_line_and_names_a_bad_one(tmp_path):
    """A kill mid-write leaves the last line cut: it is dropped (a resume rewrites it). A malformed
    line before the end is not a kill's doing, and gets an error naming it."""
    path = tmp_path / "metrics.jsonl"
    assert read_metrics(tmp_path) == []
    path.write_text('{"step": 1, "act": 0.5}\n\n{"step": 2, "act": 0.4}\n{"step": 3, "ac')
    assert [r["step"] for r in read_metrics(tmp_path)] == [1, 2]
    path.write_text('{"step": 1, "act": 0.5}\n{"step": 2, "ac\n{"step": 3, "act": 0.3}\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2: not a JSON record"):
        read_metrics(tmp_path)
    path.write_text('{"step": 1}\n[1, 2]\n{"step": 3}\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2: a metrics record must be a JSON object, got list"):
        read_metrics(tmp_path)
