"""LIBERO client: protocol helpers (always) and a real LIBERO episode against the server (only in
the LIBERO venv built by `make libero-env`; skipped with the reason otherwise)."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from futureduet.eval.libero.protocol import (
    LiberoProtocol,
    check_metadata,
    libero_state,
    quat_to_axis_angle,
    to_env_action,
    to_policy_observation,
)

REPO = Path(__file__).resolve().parents[2]
LIBERO_VENV = Path(os.environ.get("LIBERO_VENV", REPO / ".venv-libero"))


def test_axis_angle_and_state_layout():
    np.testing.assert_allclose(quat_to_axis_angle(np.array([0, 0, 0, 1.0])), 0)
    s = np.sin(np.pi / 4)
    np.testing.assert_allclose(quat_to_axis_angle(np.array([0, 0, s, s])), [0, 0, np.pi / 2], atol=1e-9)
    obs = {
        "robot0_eef_pos": np.array([0.1, 0.2, 0.3]),
        "robot0_eef_quat": np.array([1.0, 0, 0, 0]),
        "robot0_gripper_qpos": np.array([0.04, -0.04]),
        "agentview_image": np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3),
        "robot0_eye_in_hand_image": np.zeros((2, 2, 3), np.uint8),
    }
    state = libero_state(obs)
    assert state.dtype == np.float32 and state.shape == (8,)
    np.testing.assert_allclose(state, [0.1, 0.2, 0.3, np.pi, 0, 0, 0.04, -0.04], atol=1e-6)
    pol = to_policy_observation(obs, "do it")
    np.testing.assert_array_equal(pol["observation/image"], obs["agentview_image"][::-1, ::-1])
    assert pol["prompt"] == "do it"


def test_gripper_binarisation_and_metadata_check():
    p = LiberoProtocol()
    assert to_env_action(np.array([0, 0, 0, 0, 0, 0, 0.3]), p)[-1] == 1.0
    assert to_env_action(np.array([0, 0, 0, 0, 0, 0, -0.2]), p)[-1] == -1.0
    with pytest.raises(ValueError, match="7-D"):
        to_env_action(np.zeros(4), p)
    spec = {
        "observation/image": {"shape": [64, 64, 3], "dtype": "uint8"},
        "observation/wrist_image": {"shape": [64, 64, 3], "dtype": "uint8"},
        "observation/state": {"shape": [8], "dtype": "float32"},
        "prompt": {"shape": [], "dtype": "str"},
    }
    check_metadata({"input_spec": spec, "action_shape": [16, 7]})
    with pytest.raises(ValueError, match="action_dim"):
        check_metadata({"input_spec": spec, "action_shape": [16, 4]})


@pytest.mark.libero
@pytest.mark.skipif(
    not (LIBERO_VENV / "bin" / "futureduet-libero-eval").exists(),
    reason=f"LIBERO venv not built at {LIBERO_VENV} (run `make libero-env`)",
)
def test_libero_episode_against_tiny_checkpoint(libero_checkpoint, tmp_path):
    """One LIBERO episode for a few steps through the real server; success is not expected from a
    random-weight model: this checks plumbing, images, state and action shapes."""
    from futureduet.policy import Policy
    from futureduet.serving.server import PolicyServer, ServerConfig, ServerThread

    policy = Policy.from_pretrained(libero_checkpoint, device="cpu")
    out = tmp_path / "libero"
    # The client connects, then builds the LIBERO env: on a loaded 2-core machine that took more than
    # the default 60 s idle timeout, and the server rightly closed the silent connection.
    config = ServerConfig(port=0, idle_timeout_s=600)
    with ServerThread(PolicyServer(policy.new_session, policy.metadata, config)) as srv:
        cmd = [
            str(LIBERO_VENV / "bin" / "futureduet-libero-eval"),
            "--server", srv.url,
            "--suites", "libero_spatial",
            "--task-ids", "0",
            "--trials-per-task", "1",
            "--num-steps-wait", "2",
            "--max-steps", "9",
            "--resolution", "128",
            "--out", str(out),
        ]  # fmt: skip
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads((out / "results.json").read_text())
    ep = json.loads((out / "episodes" / "libero_spatial" / "task00_trial000.json").read_text())
    assert ep["steps"] == 9 and ep["last_action_shape"] == [7]
    assert ep["plans"] == 3  # replan_steps=4 in the tiny-libero config: steps 0, 4, 8
    assert ep["sent_shapes"] == {
        "observation/image": [64, 64, 3],
        "observation/wrist_image": [64, 64, 3],
        "observation/state": [8],
    }
    assert res["protocol"]["replan_steps"] == 4 and res["mean_success"] == 0.0
    assert res["suites"]["libero_spatial"]["episodes"] == 1
    assert "libero_spatial" in (out / "results.md").read_text()
