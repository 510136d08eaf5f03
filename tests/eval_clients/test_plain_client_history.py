"""A plain openpi client gets the training-time history (docs/deployment.md, "History contract").

On one checkpoint and the same simulator seeds, two clients drive `futureduet serve` through two
mw-quick episodes of one task:
- exact: `RemotePolicy` + `ActionChunkBroker` (control/reset at each episode start, every
  executed frame sent as observe_only);
- plain: openpi-client's `WebsocketClientPolicy` behind openpi's own `ActionChunkBroker`
  (replan 8, only the planning frames, never a reset reaching the server, one prompt for both).
The model must receive identical inputs at every query, and the second episode must never see a
frame of the first. The checkpoint has random weights (never trained): the check is about which
frames reach the model, not about success.
"""

import numpy as np
import pytest
import torch

TASK, SEEDS, STEPS = "button-press-topdown", (1_000_000, 1_000_001), 40


@pytest.fixture(scope="module")
def mw_policy(tmp_path_factory, text_encoder):
    """Random weights with Meta-World-scaled state statistics (so the start-pose test works in
    the units a trained checkpoint's norm_stats.json would give)."""
    from futureduet.configs import get_config
    from futureduet.policy import Policy

    torch.manual_seed(0)
    cfg = get_config("tiny")
    model = cfg.create_model()

    def feature(mean, std):
        n = len(mean)
        return {"mode": ["zscore"] * n, "mean": mean, "std": std,
                "min": [m - 3 * s for m, s in zip(mean, std)], "max": [m + 3 * s for m, s in zip(mean, std)]}

    model.norm_stats = {"action": feature([0.0] * 4, [0.5] * 4),
                        "state": feature([0.0, 0.65, 0.15, 0.5], [0.1, 0.1, 0.05, 0.3])}
    out = tmp_path_factory.mktemp("mw_ckpt")
    model.save_pretrained(out)
    return Policy.from_pretrained(out, text_encoder=text_encoder, device="cpu")


def _run(make_step, reset_each_episode):
    from futureduet.sim.rollout import make_env
    from futureduet.sim.suites import get_suite

    suite = get_suite("mw-quick")
    env = make_env(suite, suite.task(TASK), "clean", 64)
    for seed in SEEDS:
        obs = env.reset(seed)
        step = make_step()
        reset_each_episode(step)
        for _ in range(STEPS):
            obs = env.step(np.asarray(step(obs), np.float32)).obs


@pytest.mark.slow
def test_plain_openpi_client_gets_the_exact_history(mw_policy, monkeypatch):
    from openpi_client.action_chunk_broker import ActionChunkBroker as OpenpiBroker
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from futureduet.client import ActionChunkBroker
    from futureduet.client.remote import RemotePolicy
    from futureduet.serving.server import PolicyServer, ServerConfig, ServerThread

    calls: list[dict] = []
    sample = mw_policy.model.sample_actions

    def recording(obs, **kw):
        calls.append({k: v.detach().clone() for k, v in obs.items()})
        return sample(obs, **kw)

    monkeypatch.setattr(mw_policy.model, "sample_actions", recording)
    server = PolicyServer(mw_policy.new_session, mw_policy.metadata, ServerConfig(port=0))
    with ServerThread(server) as thread:
        remote = RemotePolicy(thread.url)
        assert remote.metadata["history_contract"]["query_only_exact"]
        exact = ActionChunkBroker(remote, replan_steps=remote.metadata["replan_steps"])
        _run(lambda: exact.step, lambda _: exact.reset())
        remote.close()
        exact_calls, calls[:] = list(calls), []

        client = WebsocketClientPolicy(host=thread.url)  # openpi's client, no extensions
        replan = client.get_server_metadata()["replan_steps"]
        plain = OpenpiBroker(client, action_horizon=replan)
        _run(lambda: (lambda obs: plain.infer(obs)["actions"]), lambda _: plain.reset())
        plain_calls = list(calls)

    per_episode = STEPS // 8
    assert len(exact_calls) == len(plain_calls) == len(SEEDS) * per_episode
    for i, (a, b) in enumerate(zip(exact_calls, plain_calls)):
        for k in a:
            torch.testing.assert_close(b[k], a[k], rtol=0, atol=0, msg=f"query {i}: '{k}' differs")

    # The second episode's history is built from its own frames only: query k reads the frames
    # of its queries k-3..k (stride 8 = one query apart), the first one repeated at the start.
    # (Checked by position, not by content: the first wrist frame can look alike in both episodes.)
    second = plain_calls[per_episode:]
    own = [c["wrist_images"][0, 0, -1] for c in second]  # the frame each query sent
    for k, c in enumerate(second):
        want = torch.stack([own[max(0, k - j)] for j in (3, 2, 1, 0)])
        torch.testing.assert_close(c["wrist_images"][0, 0], want, rtol=0, atol=0)
    assert not torch.equal(second[0]["main_images"], plain_calls[per_episode - 1]["main_images"])
