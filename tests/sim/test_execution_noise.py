"""DART demos (sim/execution_noise.py): correlated noise on what is executed, the clean action
on what is recorded."""

import json

import numpy as np
import pytest

from futureduet.sim.execution_noise import ExecutionNoise


def test_noise_has_the_stationary_std_and_correlation_time_it_is_given():
    noise = ExecutionNoise(0.2, 10.0, dim=3, low=-100, high=100)  # bounds far away: no clipping
    noise.reset(7)
    x = np.stack([noise.perturb(np.zeros(3)) for _ in range(40_000)]).astype(np.float64)
    assert np.allclose(x.std(0), 0.2, rtol=0.1)
    lag = 10  # the autocorrelation of an Ornstein-Uhlenbeck process at lag tau is 1/e
    r = [np.corrcoef(x[:-lag, d], x[lag:, d])[0, 1] for d in range(3)]
    assert np.allclose(r, np.exp(-1.0), atol=0.06)
    assert abs(np.corrcoef(x[:-1, 0], x[1:, 1])[0, 1]) < 0.05  # dimensions are independent


def test_noise_is_reproducible_per_seed_and_clipped_to_the_action_bounds():
    a, b = ExecutionNoise(0.5, 5.0, dim=4), ExecutionNoise(0.5, 5.0, dim=4)
    a.reset(3), b.reset(3)
    act = np.full(4, 0.9, dtype=np.float32)
    xa = np.stack([a.perturb(act) for _ in range(200)])
    xb = np.stack([b.perturb(act) for _ in range(200)])
    assert np.array_equal(xa, xb) and xa.dtype == np.float32
    assert xa.max() <= 1.0 and xa.min() >= -1.0 and (xa == 1.0).any()  # 0.9 + noise does reach the bound
    b.reset(4)
    assert not np.array_equal(b.perturb(act), xa[0])


@pytest.mark.parametrize("sigma, tau, match", [(-0.1, 10.0, "sigma"), (float("nan"), 10.0, "sigma"),
                                               (0.1, 0.0, "correlation time")])
def test_bad_noise_settings_are_refused(sigma, tau, match):
    with pytest.raises(ValueError, match=match):
        ExecutionNoise(sigma, tau, dim=4)


def test_the_env_executes_the_noisy_action_and_the_recording_keeps_the_policys():
    # A policy that always asks for zero motion: without noise the hand stays where it starts;
    # with noise it wanders, and still every recorded action is the zero the policy returned.
    from futureduet.sim.rollout import make_env, run_episode
    from futureduet.sim.suites import get_suite

    suite = get_suite("mw-quick")
    env = make_env(suite, suite.task("push"), "clean", 64)  # random motion does not solve push

    class Still:
        def reset(self):
            pass

        def step(self, obs):
            return np.zeros(suite.action_dim, dtype=np.float32)

    clean = run_episode(env, Still(), 5, record=True)
    noisy = run_episode(env, Still(), 5, record=True, execution_noise=ExecutionNoise(0.3, 10.0, suite.action_dim))
    for res in (clean, noisy):
        assert np.array_equal(res.frames["action"], np.zeros_like(res.frames["action"]))
    hand = lambda r: r.frames["observation.state"][:, :3]
    assert np.abs(hand(clean) - hand(clean)[0]).max() < 1e-2  # the hand only settles (~5 mm)
    assert len(noisy.frames["action"]) == len(clean.frames["action"])  # both ran to the time limit
    assert np.abs(hand(noisy) - hand(clean)).max() > 2e-2  # centimetres away from it


def test_dart_demos_record_their_noise_and_refuse_a_resume_with_other_noise(tmp_path):
    from futureduet.sim.demos import DemoConfig, run_demos

    cfg = DemoConfig(suite="mw-quick", setting="clean", episodes=1, out=str(tmp_path / "d"), progress=False,
                     tasks=("drawer-close",), action_noise=0.1)
    report = run_demos(cfg)
    assert report["tasks"]["drawer-close"]["kept"] == 1
    assert report["action_noise"] == {"kind": "ornstein-uhlenbeck (DART)", "sigma": 0.1, "tau_steps": 10.0}
    assert json.loads((tmp_path / "d" / "demo_report.json").read_text())["action_noise"]["sigma"] == 0.1
    with pytest.raises(ValueError, match="holds demos made with"):
        run_demos(DemoConfig(suite="mw-quick", setting="clean", episodes=1, out=str(tmp_path / "d"),
                             progress=False, tasks=("drawer-close",), action_noise=0.2))
    with pytest.raises(ValueError, match="--action-noise must be >= 0"):
        run_demos(DemoConfig(suite="mw-quick", setting="clean", episodes=1, out=str(tmp_path / "e"),
                             progress=False, action_noise=-1.0))
