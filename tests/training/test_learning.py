"""A short tiny-preset run whose action loss falls; frozen parts get no grads or optimiser state."""

import statistics

import pytest
import torch
from safetensors.torch import load_file
from training_helpers import train_args

from futureduet.training.cli import main, parse_args
from futureduet.training.data import BatchStream
from futureduet.training.observe import read_metrics
from futureduet.training.optim import WarmupCosine, build_optimizer


def _act_loss(model, batch, draws=6) -> float:
    # Averaged over fixed noise/timestep draws: a single draw's loss varies more than training moves it.
    with torch.no_grad():
        return statistics.mean(float(model.compute_loss(batch, torch.Generator().manual_seed(d))["act"])
                               for d in range(draws))


@pytest.mark.slow
def test_action_loss_falls(tmp_path):
    run = tmp_path / "r"
    # One fixed batch (fake_pool 1) at lr 3e-3: 30 steps fit it visibly on CPU.
    args = train_args(run, "--steps", 30, "--lr", "3e-3", "--fake-pool", 1, "--save-every", 100, "--ema-decay", 0.9)
    cfg = parse_args(args)
    assert main(args) == 0
    torch.manual_seed(cfg.seed)  # the trainer builds the model right after seeding: the initial weights
    model = cfg.model.create_model().eval()
    batch = BatchStream(cfg.model, batch_size=cfg.batch_size, seed=cfg.seed, rank=0, world=1, fake_pool=1).next(0)
    before = _act_loss(model, batch)
    model.load_state_dict(load_file(str(run / "checkpoints" / "step_00000030" / "model.safetensors")))
    after = _act_loss(model, batch)
    assert after < 0.8 * before, (before, after)
    assert (run / "checkpoints" / "step_00000030" / "ema.safetensors").is_file()
    assert len(read_metrics(run)) == 30


def test_schedule_warmup_and_cosine():
    f = WarmupCosine(total=100, warmup_frac=0.05)
    assert [round(f(s), 3) for s in range(5)] == [0.2, 0.4, 0.6, 0.8, 1.0]
    assert f(5) == 1.0 and abs(f(52) - 0.5) < 0.02 and f(99) < 0.01


def test_frozen_parts_not_in_optimizer(tmp_path):
    from futureduet.configs import get_config

    cfg = parse_args(["--config", "tiny-heavy-encoder", "--out", str(tmp_path)])
    model = cfg.model.create_model()
    from futureduet.training.trainer import freeze_frozen_parts

    assert set(freeze_frozen_parts(model)) == {"codec", "wrist_encoder.teacher"}
    opt = build_optimizer(model, cfg)
    in_opt = {id(p) for g in opt.param_groups for p in g["params"]}
    frozen = list(model.codec.parameters()) + list(model.wrist_encoder.teacher.parameters())
    assert frozen and not any(id(p) in in_opt for p in frozen)
    # Fast-WAM's optimiser; tiny sizes take the CPU recipe's lr (training/recipe.py, tests/training/test_recipe.py).
    assert cfg.lr == 3e-4 and tuple(cfg.betas) == (0.9, 0.95) and cfg.weight_decay == 0.01 and cfg.grad_clip == 1.0
    assert get_config("tiny").name == "tiny"


def test_overrides_reach_the_model_config(tmp_path):
    cfg = parse_args(["--config", "tiny", "--out", str(tmp_path), "--model.loss.lambda-wrist", "0.5",
                      "--teacher", "/x/teacher", "--steps", "7"])
    assert cfg.model.loss.lambda_wrist == 0.5 and cfg.steps == 7
    assert cfg.model.wrist.teacher.pretrained_path == "/x/teacher"


@pytest.mark.slow
def test_periodic_eval_logs_success(tmp_path):
    run = tmp_path / "r"
    assert main(train_args(run, "--steps", 2, "--eval-every", 1, "--eval-episodes", 1, "--eval-tasks",
                           "button-press-topdown", "--save-every", 10)) == 0
    evals = [r for r in read_metrics(run) if "eval/success" in r]
    assert [r["step"] for r in evals] == [1, 2]  # every N steps and at the end
    assert all(0.0 <= r["eval/success"] <= 1.0 for r in evals)
    assert (run / "eval" / "step_00000002" / "results.json").is_file()
