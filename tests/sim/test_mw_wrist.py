"""The mw-wrist suite (small or hidden parts in the main view): each task's expert succeeds and its
oracle mask finds the part in the main view on every frame, so the suite can be recorded and
supervised like mw10."""

import pytest

from futureduet.sim.rollout import ExpertPolicy, make_env, run_episode
from futureduet.sim.suites import get_suite

SUITE = get_suite("mw-wrist")


@pytest.mark.slow
@pytest.mark.parametrize("task", ["button-press-wall", "door-unlock", "pick-out-of-hole"])
def test_mw_wrist_expert_succeeds_with_the_part_in_view(task):
    spec = SUITE.task(task)
    env = make_env(SUITE, spec, "clean", 64)
    try:
        res = run_episode(env, ExpertPolicy(env), seed=1, record=True, oracle=True)
        assert res.success and res.length < spec.max_steps, (task, res.length)
        masks = res.oracle["masks"]
        assert (masks[:, 0].reshape(len(masks), -1).sum(1) > 0).all(), task
        # A target mask is valid only where the goal marker is drawn (door-unlock's is hidden).
        assert bool(res.oracle["mask_valid"][1]) == (spec.target is not None)
        if spec.target is not None:
            assert masks[:, 1].sum() > 0
    finally:
        env.close()


def test_mw_wrist_shares_mw10s_interface():
    mw10 = get_suite("mw10")
    assert (SUITE.action_dim, SUITE.state_dim, SUITE.wrist_keys, SUITE.fps) == (
        mw10.action_dim, mw10.state_dim, mw10.wrist_keys, mw10.fps)
    assert "drawer-open" in SUITE.task_names  # the one mw10 task the screens kept
