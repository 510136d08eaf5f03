"""Golden values of `train()`: fixed-seed losses and the deployed model's sampled actions.

The `tiny` preset (2 video layers, so it stays a ~10 s test) on fake batches (TrainConfig with
data=None) for 3 steps with gradient accumulation 2, an EMA, a save mid-run and the export. The
expected numbers in golden/tiny_fake.json were produced by the code this pins (the trainer before
its split into named functions, issue 13 item 4): a refactor of the loop must reproduce them.

Regenerate (only when a change is MEANT to alter what training computes, and say so in the commit):
    FUTUREDUET_REGEN_GOLDEN=1 .venv/bin/python -m pytest -q tests/training/test_golden.py
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

GOLDEN = Path(__file__).parent / "golden" / "tiny_fake.json"
TERMS = ("total", "act", "rgb", "mask", "skeleton", "wrist", "lr", "grad_norm")
RTOL, ATOL = 1e-5, 1e-6

pytestmark = pytest.mark.skipif(torch.cuda.is_available(), reason="golden values are CPU fp32 numbers")


def _config(out: Path):
    from training_helpers import train_args

    from futureduet.training.cli import parse_args

    return parse_args(train_args(out, "--steps", 3, "--lr", 1e-4, "--grad-accum", 2, "--ema-decay", 0.9, "--save-every", 2,
                                 "--mixed-precision", "no", "--seed", 7))


def _run(tmp_path: Path) -> dict:
    from futureduet.policy import Policy
    from futureduet.policy.spec import fake_policy_observation
    from futureduet.policy.testing import HashTextEncoder
    from futureduet.training.observe import read_metrics
    from futureduet.training.trainer import train

    cfg = _config(tmp_path / "run")
    assert train(cfg) == 0
    rows = read_metrics(tmp_path / "run")
    losses = [{k: float(r[k]) for k in TERMS if k in r} for r in rows]
    m = cfg.model
    policy = Policy.from_pretrained(tmp_path / "run" / "deployed", device="cpu", seed=0,
                                    text_encoder=HashTextEncoder(m.text_len, m.video.text_dim))
    actions = [policy.infer(fake_policy_observation(m, seed=s))["actions"].tolist() for s in (1, 2)]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    return {"steps": [r["step"] for r in rows], "losses": losses, "actions": actions,
            "param_checksums": summary["rank_param_checksums"][0]}


def test_training_reproduces_the_golden_values(tmp_path):
    got = _run(tmp_path)
    if os.environ.get("FUTUREDUET_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
        pytest.skip(f"wrote {GOLDEN}")
    want = json.loads(GOLDEN.read_text())
    assert got["steps"] == want["steps"] == [1, 2, 3]
    for step, (g, w) in enumerate(zip(got["losses"], want["losses"], strict=True), start=1):
        assert g.keys() == w.keys(), step
        for k in w:
            assert g[k] == pytest.approx(w[k], rel=RTOL, abs=ATOL), (step, k)
    np.testing.assert_allclose(np.array(got["actions"]), np.array(want["actions"]), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(got["param_checksums"], want["param_checksums"], rtol=1e-6)
