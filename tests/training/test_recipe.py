"""The tiny presets train with the CPU recipe (training/recipe.py); paper presets keep Fast-WAM's."""

import pytest

from futureduet.training.cli import parse_args
from futureduet.training.config import TrainConfig
from futureduet.training.recipe import TINY_RECIPE


@pytest.mark.parametrize("preset", ["tiny", "fastwam-tiny", "tiny-bimanual"])
def test_tiny_presets_get_the_cpu_recipe(preset, tmp_path):
    cfg = parse_args(["--config", preset, "--out", str(tmp_path / "run")])
    assert (cfg.lr, cfg.ema_decay, cfg.steps) == (TINY_RECIPE["lr"], TINY_RECIPE["ema_decay"], TINY_RECIPE["steps"])


def test_paper_presets_keep_fast_wams_recipe(tmp_path):
    cfg = parse_args(["--config", "paper-libero", "--out", str(tmp_path / "run")])
    base = TrainConfig(model=cfg.model)
    assert (cfg.lr, cfg.ema_decay, cfg.steps) == (base.lr, None, base.steps) == (1e-4, None, 1000)


def test_the_command_line_wins_over_the_recipe(tmp_path):
    cfg = parse_args(["--config", "tiny", "--out", str(tmp_path / "run"), "--lr", "1e-4", "--ema-decay", "None"])
    assert cfg.lr == 1e-4 and cfg.ema_decay is None
