"""One bimanual task: the scripted expert succeeds, with both wrist views and 14-D actions."""

import numpy as np
import pytest

from futureduet.sim.rollout import ExpertPolicy, make_env, run_episode
from futureduet.sim.suites import get_suite


@pytest.mark.slow
def test_two_arm_peg_in_hole_expert_succeeds():
    suite = get_suite("bimanual")
    env = make_env(suite, suite.task("two-arm-peg-in-hole"), "randomized", 64)
    res = run_episode(env, ExpertPolicy(env), seed=3, record=True, oracle=True)
    assert res.success
    f = res.frames
    for key in ("observation.images.main", "observation.images.wrist_left", "observation.images.wrist_right"):
        assert f[key].shape == (res.length, 64, 64, 3) and f[key].dtype == np.uint8
    assert f["action"].shape == (res.length, 14) and f["observation.state"].shape == (res.length, 14)
    assert res.oracle["masks"][:, 0].sum() > 0 and res.oracle["mask_valid"].all()
    assert res.oracle["link_positions"].shape[1] == len(env.skeleton_bodies())
    env.close()


@pytest.mark.slow
def test_two_arm_handover_expert_succeeds():
    suite = get_suite("bimanual")
    task = suite.task("two-arm-handover")
    env = make_env(suite, task, "clean", 64)
    try:
        res = run_episode(env, ExpertPolicy(env), seed=1)
        assert res.success and res.length < task.max_steps, (res.seed, res.length)
    finally:
        env.close()


@pytest.mark.slow
def test_robosuite_episodes_depend_on_their_seed_only():
    # robosuite draws placements and object geometry from its own Generator: the same seed must
    # give the same scene in a fresh env and after other episodes, and a new seed a new scene.
    suite = get_suite("bimanual")
    task = suite.task("two-arm-handover")
    a, b = make_env(suite, task, "clean", 32), make_env(suite, task, "clean", 32)
    try:
        assert a.env.hammer.handle_length == b.env.hammer.handle_length
        a.reset(7)
        first = a.data.qpos.copy()
        b.reset(3)
        other = b.data.qpos.copy()
        b.reset(7)
        np.testing.assert_array_equal(b.data.qpos, first)
        assert np.abs(other - first).max() > 1e-3
    finally:
        a.close()
        b.close()


def test_building_a_robosuite_env_logs_no_warnings(capfd):
    # robosuite warns about unused controller parts on every build (and about optional
    # dependencies on import); a demo run builds hundreds of envs, so these must stay quiet.
    suite = get_suite("bimanual")
    env = make_env(suite, suite.task("two-arm-lift"), "clean", 32)
    env.close()
    err = capfd.readouterr().err
    assert "[robosuite WARNING]" not in err, err[:500]
