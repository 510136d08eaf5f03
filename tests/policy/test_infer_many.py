"""`Policy.infer_many` and the episode batcher of `eval sim --batch` (eval/batched.py)."""

import numpy as np
import pytest

from futureduet.eval.batched import run_batched
from futureduet.policy.spec import fake_policy_observation


def _episode_obs(cfg, episode: int, step: int, prompt="pick up the block"):
    return fake_policy_observation(cfg, seed=1000 * episode + step, prompt=prompt)


def test_infer_many_equals_infer_session_by_session(tiny_policy):
    # Three sessions at different points of their episodes, one of them with another prompt (other
    # length: its own model call): each chunk is what that session's own `infer` returns.
    cfg = tiny_policy.config
    prompts = ["pick up the block", "open the drawer now please", "pick up the block"]
    batched = [tiny_policy.new_session() for _ in prompts]
    alone = [tiny_policy.new_session() for _ in prompts]
    for s in (*batched, *alone):
        s.reset()
    for step in range(3):
        obs = [_episode_obs(cfg, e, step, p) for e, p in enumerate(prompts)]
        got = type(tiny_policy).infer_many(batched, [dict(o) for o in obs])
        want = [s.infer(dict(o)) for s, o in zip(alone, obs)]
        for g, w in zip(got, want):
            assert g["actions"].dtype == np.float32 and g["actions"].shape == w["actions"].shape
            np.testing.assert_allclose(g["actions"], w["actions"], rtol=1e-4, atol=1e-5)
    assert [s.episode_steps for s in batched] == [3, 3, 3]


def test_infer_many_refuses_what_it_cannot_batch(tiny_policy, tiny_checkpoint, text_encoder):
    from futureduet.policy import Policy

    cfg = tiny_policy.config
    other = Policy.from_pretrained(tiny_checkpoint, text_encoder=text_encoder, device="cpu")
    with pytest.raises(ValueError, match="different policies"):
        Policy.infer_many([tiny_policy.new_session(), other], [_episode_obs(cfg, 0, 0)] * 2)
    with pytest.raises(ValueError, match="one observation per session"):
        Policy.infer_many([tiny_policy.new_session()], [])
    with pytest.raises(ValueError, match="observe_only"):
        Policy.infer_many([tiny_policy.new_session()], [{**_episode_obs(cfg, 0, 0), "control/observe_only": True}])


def test_batcher_meets_the_calls_of_every_running_episode(tiny_policy):
    # Five "episodes" of unequal length on three lanes: each episode's chunks equal a lone
    # session's, and the model is called once per round of queries, not once per query.
    cfg = tiny_policy.config
    lengths = [3, 1, 2, 3, 2]

    def episode(session, item):
        e, n = item
        session.reset()
        return [session.infer(_episode_obs(cfg, e, k))["actions"] for k in range(n)]

    from futureduet.policy import Policy

    calls = []
    real = Policy.infer_many

    def counting(sessions, observations, **kw):
        calls.append(len(sessions))
        return real(sessions, observations, **kw)

    Policy.infer_many = staticmethod(counting)
    try:
        got = run_batched(tiny_policy, list(enumerate(lengths)), episode, batch=3)
    finally:
        Policy.infer_many = staticmethod(real)
    for e, n in enumerate(lengths):
        lone = tiny_policy.new_session()
        lone.reset()
        for k in range(n):
            np.testing.assert_allclose(got[e][k], lone.infer(_episode_obs(cfg, e, k))["actions"], rtol=1e-4, atol=1e-5)
    assert sum(calls) == sum(lengths) and len(calls) < sum(lengths)  # 11 queries met in fewer calls


def test_a_refused_observation_fails_its_episode_only_and_none_hangs(tiny_policy):
    cfg = tiny_policy.config

    def episode(session, item):
        obs = _episode_obs(cfg, item, 0)
        if item == 1:
            obs["observation/state"] = np.full_like(obs["observation/state"], np.nan)
        try:
            session.infer(obs)
            return "ok"
        except Exception as e:  # noqa: BLE001
            return type(e).__name__

    got = run_batched(tiny_policy, [0, 1, 2], episode, batch=3)
    assert got == ["ok", "ObservationError", "ok"]  # the refused episode fails alone
