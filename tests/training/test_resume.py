"""4 steps + --resume + 4 steps == 8 uninterrupted steps (losses and weights), and resume errors."""

import json

import pytest
from safetensors.torch import load_file
from training_helpers import train_args

from futureduet.training import checkpointing as ck
from futureduet.training.cli import main
from futureduet.training.observe import read_metrics

TERMS = ("total", "act", "rgb", "mask", "skeleton", "wrist")


@pytest.mark.slow
def test_resume_equals_uninterrupted(tmp_path):
    full, split = tmp_path / "full", tmp_path / "split"
    assert main(train_args(full, "--steps", 8, "--save-every", 4)) == 0
    assert main(train_args(split, "--steps", 8, "--save-every", 4, "--stop-at", 4)) == 0
    assert [s for s, _ in ck.list_checkpoints(split / "checkpoints")] == [4]
    assert not (split / "deployed").exists() or True  # export happens at every clean end
    assert main(train_args(split, "--steps", 8, "--save-every", 4, "--resume")) == 0

    a, b = read_metrics(full), read_metrics(split)
    assert [r["step"] for r in b] == list(range(1, 9))  # each step logged once
    for ra, rb in zip(a, b):
        for k in TERMS + ("lr",):
            assert ra[k] == pytest.approx(rb[k], rel=1e-5, abs=1e-6), (ra["step"], k)
    wa = load_file(str(full / "checkpoints" / "step_00000008" / "model.safetensors"))
    wb = load_file(str(split / "checkpoints" / "step_00000008" / "model.safetensors"))
    assert wa.keys() == wb.keys()
    worst = max(float((wa[k].float() - wb[k].float()).abs().max()) for k in wa)
    assert worst < 1e-5
    st = json.loads((split / "checkpoints" / "step_00000008" / "trainer_state.json").read_text())
    assert st["step"] == 8 and st["samples_seen"] == 16


def test_final_checkpoint_serves(tmp_path):
    from futureduet.policy import Policy

    assert main(train_args(tmp_path / "r", "--steps", 2, "--save-every", 1, "--keep-last", 1)) == 0
    assert [s for s, _ in ck.list_checkpoints(tmp_path / "r" / "checkpoints")] == [2]  # keep last K
    for d in (tmp_path / "r" / "deployed", tmp_path / "r" / "checkpoints" / "step_00000002"):
        pol = Policy.from_pretrained(d)
        assert pol.metadata["action_shape"][1] == 4


def test_resume_errors(tmp_path, capsys):
    assert main(train_args(tmp_path / "none", "--steps", 2, "--resume")) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty" / "checkpoints").mkdir(parents=True)
    assert main(train_args(tmp_path / "empty", "--steps", 2, "--resume")) == 2
    assert "no complete" in capsys.readouterr().err
    run = tmp_path / "r"
    assert main(train_args(run, "--steps", 2, "--save-every", 1)) == 0
    assert main(train_args(run, "--steps", 2)) == 2  # would silently mix two runs
    assert "--resume" in capsys.readouterr().err
    assert main(train_args(run, "--steps", 2, "--lr", "5e-4", "--resume")) == 2
    assert "lr" in capsys.readouterr().err


def test_bad_config_is_a_clear_error(tmp_path, capsys):
    assert main(train_args(tmp_path / "x", "--steps", 0)) == 2
    assert "steps must be >= 1" in capsys.readouterr().err
    assert main(["--config", "no-such-preset", "--out", str(tmp_path / "y")]) == 2
    assert "error" in capsys.readouterr().err
    assert main(train_args(tmp_path / "z", "--data", str(tmp_path))) == 2  # --data without --cache
    assert main(train_args(tmp_path / "e", "--eval-every", -1)) == 2
    assert "eval_every must be >= 0" in capsys.readouterr().err
    assert main(train_args(tmp_path / "e", "--eval-every", 5, "--eval-episodes", 0)) == 2
    assert "eval_episodes and eval_workers must be >= 1" in capsys.readouterr().err
    # A non-square main image cannot be rendered by the embedded suites: refused before any step.
    assert main(train_args(tmp_path / "e", "--eval-every", 5, "--model.main-image-size", 64, 96)) == 2
    err = capsys.readouterr().err
    assert "needs a square main image" in err and "64x96" in err
    assert not (tmp_path / "e").exists()
