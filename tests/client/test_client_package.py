"""futureduet.client: torch-free (checked in a fresh interpreter), the one chunk executor's replan
default, and the clients that use it."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from futureduet.client import ActionChunkBroker, replan_steps_from

CLIENT_MODULES = (
    "futureduet.client",
    "futureduet.client.codec",
    "futureduet.client.remote",
    "futureduet.client.broker",
    "futureduet.client.image_fit",
    "futureduet.eval.libero.client",  # the LIBERO venv has no torch
    "futureduet.eval.robotwin.deploy_policy",  # RoboTwin's env keeps its own torch; the server path needs none
    "futureduet.policy.validation",
    "futureduet.policy.spec",
)


def test_client_imports_no_torch_in_a_fresh_interpreter():
    code = textwrap.dedent(f"""
        import importlib, sys
        for name in {CLIENT_MODULES!r}:
            importlib.import_module(name)
        heavy = sorted(m for m in ("torch", "torchvision", "transformers", "accelerate") if m in sys.modules)
        assert not heavy, f"importing the client pulled {{heavy}}"
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_replan_default_is_the_checkpoints_metadata():
    assert replan_steps_from({"replan_steps": 8}) == 8
    assert replan_steps_from({"replan_steps": 8}, 3) == 3  # a client's own setting wins
    assert replan_steps_from({}, 5) == 5
    with pytest.raises(ValueError, match="no replan_steps"):
        replan_steps_from({})
    for bad in (0, -1, 2.5, True, "8"):
        with pytest.raises(ValueError, match=">= 1"):
            replan_steps_from({"replan_steps": bad})


class _Chunks:
    def __init__(self):
        self.calls = []
        self.metadata = {"replan_steps": 3}

    def reset(self):
        self.calls.append("reset")

    def infer(self, obs):
        self.calls.append("infer")
        return {"actions": np.arange(10, dtype=np.float32).reshape(5, 2) + 10 * self.calls.count("infer")}

    def observe(self, obs):
        self.calls.append("observe")


def test_broker_for_policy_reads_the_metadata():
    pol = _Chunks()
    broker = ActionChunkBroker.for_policy(pol)
    assert broker.replan_steps == 3 and ActionChunkBroker.for_policy(pol, 2).replan_steps == 2
    broker.reset()
    acts = [broker.step({}) for _ in range(4)]
    assert pol.calls == ["reset", "infer", "observe", "observe", "infer"]
    np.testing.assert_array_equal(acts[3], [20, 21])  # the second chunk's first action


def test_run_episode_executes_chunks_through_the_broker():
    # sim/rollout.py has no chunk queue of its own: eval sim hands it the broker.
    from futureduet.sim.rollout import run_episode

    class Env:
        suite = type("S", (), {"image_keys": ("observation/image",), "action_dim": 2, "name": "fake"})()
        task = type("T", (), {"name": "t"})()
        steps = 0

        def reset(self, seed):
            return {"observation/image": np.zeros((2, 2, 3), np.uint8)}

        @property
        def done_by_time(self):
            return self.steps >= 3

        def step(self, action):
            self.steps += 1
            return type("R", (), {"obs": self.reset(0), "success": False})()

    pol = _Chunks()
    res = run_episode(Env(), ActionChunkBroker(pol, 2), seed=0)
    assert res.length == 3 and pol.calls == ["reset", "infer", "observe", "infer"]


def test_libero_and_robotwin_default_to_the_metadata(tmp_path):
    from futureduet.eval.robotwin.install import YML

    assert "replan_steps: null" in YML  # the installed deploy_policy.yml leaves it to the checkpoint
    with pytest.raises(ValueError, match="replan_steps"):
        ActionChunkBroker.for_policy(type("P", (), {"metadata": {}, "infer": None, "reset": None})())
