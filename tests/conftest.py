"""Session-wide settings and the fixtures several test folders share."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import pytest
import torch

# The tiny models' matmuls gain nothing from a second thread, and on a 2-core machine shared with
# simulator worker processes spin-waiting threads make them several times slower.
torch.set_num_threads(1)

sys.path.insert(0, str(Path(__file__).parent / "data"))  # fake_lerobot: small datasets in source layouts


# ---- datasets and caches (tests/data, tests/targets) ---------------------------------------------
@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    import fake_lerobot

    return fake_lerobot.session_dataset(tmp_path_factory)


@pytest.fixture(scope="session")
def tiny_cache(tiny_dataset, tmp_path_factory):
    import fake_lerobot

    return fake_lerobot.session_cache(tmp_path_factory)


# ---- a tiny RANDOM-WEIGHT checkpoint (not trained) and its policy (tests/policy, tests/serving) -----
@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    from futureduet.policy.testing import make_tiny_checkpoint

    return make_tiny_checkpoint(tmp_path_factory.getbasetemp() / "ckpt_tiny", "tiny")


@pytest.fixture(scope="session")
def text_encoder():
    """The real MiniLM encoder the policy uses (a hash encoder only if its package is missing)."""
    from futureduet.configs import get_config
    from futureduet.policy.testing import HashTextEncoder

    cfg = get_config("tiny")
    try:
        from futureduet.targets.text import TextEncoder

        return TextEncoder.from_config(cfg)
    except ImportError:
        return HashTextEncoder(cfg.text_len, cfg.video.text_dim)


@pytest.fixture(scope="session")
def tiny_policy(tiny_checkpoint, text_encoder):
    from futureduet.policy import Policy

    return Policy.from_pretrained(tiny_checkpoint, text_encoder=text_encoder, device="cpu")


# ---- one small mw-quick demo dataset with oracle targets (tests/sim, tests/diagnostics) ----------
@pytest.fixture(scope="session")
def quick_demos(tmp_path_factory):
    """One expert episode of every mw-quick task at 64x64, written by `sim demos`."""
    from futureduet.sim.demos import DemoConfig, run_demos

    out = tmp_path_factory.mktemp("mwq")
    report = run_demos(DemoConfig(suite="mw-quick", setting="clean", episodes=1, out=str(out),
                                  progress=False))
    return out, report
