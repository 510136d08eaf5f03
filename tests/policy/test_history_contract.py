"""The history contract: frames picked by control step, query-only sessions, episode starts."""

import numpy as np
import pytest
import torch

from futureduet.data.windows import WindowSpec
from futureduet.policy.history import EpisodeHistory, FrameHistory, StartPoseDetector
from futureduet.policy.spec import fake_policy_observation


def _frame(step: int) -> torch.Tensor:
    return torch.full((3, 2, 2), float(step))


def test_frames_are_picked_by_step_with_edge_padding_and_fill():
    h = FrameHistory(4, stride=8)
    for t in range(41):
        h.push(_frame(t), t)
        # Training reads the same raw frames (data/windows.py) for a window starting at t.
        want = np.maximum(t - 8 * np.arange(3, -1, -1), 0).tolist()
        assert h.picked_steps() == want
        assert h.stacked()[:, 0, 0, 0].tolist() == [float(s) for s in want]
    assert len(h) <= 3 * 8 + 1  # old frames are dropped
    # Only every 8th step recorded (a query-only client): the same frames at stride 8.
    q = FrameHistory(4, stride=8)
    for t in range(0, 41, 8):
        q.push(_frame(t), t)
    assert q.picked_steps() == [16, 24, 32, 40] and len(q) == 4
    # Stride 1 with frames 8 apart: the missing steps are filled by the latest earlier frame.
    f = FrameHistory(4, stride=1)
    for t in (0, 8, 16):
        f.push(_frame(t), t)
    assert f.picked_steps() == [8, 8, 8, 16]
    with pytest.raises(ValueError, match="not after"):
        f.push(_frame(3), 3)


def test_window_spec_and_policy_history_agree():
    import futureduet

    cfg = futureduet.get_config("tiny")
    spec = WindowSpec.from_config(cfg)
    h = EpisodeHistory(1, cfg.wrist.history, cfg.wrist.history_stride)
    for t in range(60):
        h.push(_frame(t), [_frame(t)])
        assert h.picked_steps() == spec.wrist_history_indices(t).tolist()


def test_query_only_steps_and_start_pose_detection():
    h = EpisodeHistory(1, 4, 8, query_gap=8)
    h.expect_query_only()
    home, away = np.zeros(3), np.array([0.5, 0.0, 0.0])
    h.push(_frame(0), [_frame(0)], query=True, state=home)
    for k, s in enumerate([home, away * 0.5, away, away * 0.4]):  # back near home, not within tolerance
        assert not h.starts_new_episode(s)
        h.push(_frame(k + 1), [_frame(k + 1)], query=True, state=s)
    assert h.step == 4 * 8
    assert h.starts_new_episode(home + 0.12)  # back at the start pose after moving away
    # A client that uses an extension is exact: one step per frame, no guessing of episode starts.
    h.client_used_extension()
    h.push(_frame(9), [_frame(9)], query=True, state=away)
    assert h.step == 33 and not h.starts_new_episode(home)
    d = StartPoseDetector()
    d.start_episode(home)
    assert not d.is_new_episode(home)  # never left the start pose: the same episode


def test_query_only_session_sees_what_an_every_frame_session_sees(tiny_policy):
    """In process, without a simulator: the same observation sequence shown every frame (exact)
    or only every replan_steps-th frame (query-only) gives the model the same inputs."""
    cfg = tiny_policy.config
    r = cfg.replan_steps
    assert cfg.wrist.history_stride % r == 0
    meta = tiny_policy.metadata["history_contract"]
    assert meta["query_only_exact"] and meta["history_stride"] == cfg.wrist.history_stride
    frames = [fake_policy_observation(cfg, seed=100 + t) for t in range(5 * r + 1)]
    exact, plain = tiny_policy.new_session(), tiny_policy.new_session()
    exact.reset()
    plain.expect_query_only()
    for t, obs in enumerate(frames):
        if t % r:
            exact.observe(dict(obs))
            continue
        a = exact.prepare(dict(obs))
        b = plain.prepare(dict(obs))
        assert a.keys() == b.keys()
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=f"{k} differs at step {t}")
    assert exact._history.picked_steps() == plain._history.picked_steps() == [16, 24, 32, 40]


def test_query_only_session_restarts_at_the_start_pose(tiny_policy):
    cfg = tiny_policy.config
    s = tiny_policy.new_session()
    s.expect_query_only()
    home = np.array([0.3, -0.3, 0.0, -0.3], np.float32)  # the synthetic stats' mean-ish state
    def obs(seed, state):
        o = fake_policy_observation(cfg, seed=seed)
        o["observation/state"] = state.astype(np.float32)
        return o
    s.infer(obs(0, home))
    s.infer(obs(1, home + 2.0))  # moved away
    first = s.infer(obs(2, home + 2.0))["actions"]
    assert s.episode_steps == 3
    again = s.infer(obs(0, home))["actions"]  # back at the start pose: a new episode
    assert s.episode_steps == 1 and s._history.picked_steps() == [0, 0, 0, 0]
    fresh = tiny_policy.new_session()
    fresh.expect_query_only()
    np.testing.assert_array_equal(again, fresh.infer(obs(0, home))["actions"])  # noise restarted too
    assert not np.array_equal(first, again)


def test_broker_without_observes_declares_its_queries_replan_steps_apart(tiny_policy):
    from futureduet.client import ActionChunkBroker

    cfg = tiny_policy.config
    session = tiny_policy.new_session()
    broker = ActionChunkBroker(session, replan_steps=cfg.replan_steps, observe_between=False)
    broker.reset()
    for t in range(2 * cfg.replan_steps + 1):
        broker.step(fake_policy_observation(cfg, seed=t))
    assert session.episode_steps == 3 and session._history.picked_steps() == [0, 0, 8, 16]
