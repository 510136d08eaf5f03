"""The websocket server over a tiny random-weight checkpoint: openpi-client round trip, errors,
API key, per-connection sessions, message size limit, internal errors."""

import threading

import numpy as np
import pytest
from openpi_client import websocket_client_policy
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from futureduet.client.codec import packb, unpackb
from futureduet.client.remote import RemotePolicy, RemotePolicyError, healthz
from futureduet.policy.spec import fake_policy_observation
from futureduet.serving.server import PolicyServer, ServerConfig, ServerThread, error_delay


def test_openpi_client_round_trip(server, tiny_policy):
    client = websocket_client_policy.WebsocketClientPolicy(host=server.url)
    md = client.get_server_metadata()
    assert md["action_shape"] == tiny_policy.metadata["action_shape"]
    assert md["input_spec"]["observation/image"]["shape"] == [64, 64, 3]
    obs = fake_policy_observation(tiny_policy.config)
    out = client.infer(obs)
    assert out["actions"].shape == tuple(md["action_shape"]) and out["actions"].dtype == np.float32
    assert np.isfinite(out["actions"]).all()
    assert out["server_timing"]["infer_ms"] > 0 and "prev_total_ms" not in out["server_timing"]
    out2 = client.infer(obs)
    assert out2["server_timing"]["prev_total_ms"] >= out["server_timing"]["infer_ms"] * 0.5
    assert healthz(server.url) == 200


def test_bad_input_gets_error_frame_and_connection_survives(server, tiny_policy):
    client = websocket_client_policy.WebsocketClientPolicy(host=server.url)
    obs = fake_policy_observation(tiny_policy.config)
    bad = {**obs, "observation/wrist_image": np.zeros((32, 48, 3), np.uint8)}
    with pytest.raises(RuntimeError) as e:
        client.infer(bad)
    msg = str(e.value)
    assert "observation/wrist_image" in msg and "[64, 64, 3]" in msg and "[32, 48, 3]" in msg
    assert "Traceback" not in msg
    assert client.infer(obs)["actions"].shape == (16, 4)


def test_api_key_is_required_when_set(tiny_policy):
    cfg = ServerConfig(port=0, api_key="s3cret")
    with ServerThread(PolicyServer(tiny_policy.new_session, tiny_policy.metadata, cfg)) as srv:
        with pytest.raises(InvalidStatus) as e:
            connect(srv.url, open_timeout=10)
        assert e.value.response.status_code == 401
        with pytest.raises(InvalidStatus):
            connect(srv.url, open_timeout=10, additional_headers={"Authorization": "Api-Key wrong"})
        assert healthz(srv.url) == 200
        client = websocket_client_policy.WebsocketClientPolicy(host=srv.url, api_key="s3cret")
        assert client.infer(fake_policy_observation(tiny_policy.config))["actions"].shape == (16, 4)


def test_concurrent_clients_keep_separate_episode_histories(server, tiny_policy):
    """Two clients interleave different episodes; each must match a solo run of its own episode."""
    cfg = tiny_policy.config
    episodes = {
        name: [fake_policy_observation(cfg, seed=seed + k) for k in range(4)]
        for name, seed in (("a", 0), ("b", 50))
    }
    expected = {}
    for name, seq in episodes.items():
        solo = tiny_policy.new_session()
        expected[name] = []
        for k, obs in enumerate(seq):
            if k % 2:
                solo.observe(obs)
            else:
                expected[name].append(solo.infer(obs)["actions"])

    results, errors = {}, []
    barrier = threading.Barrier(2)

    def run(name):
        try:
            remote = RemotePolicy(server.url)
            barrier.wait(timeout=30)
            results[name] = []
            for k, obs in enumerate(episodes[name]):
                if k % 2:
                    remote.observe(obs)
                else:
                    results[name].append(remote.infer(obs)["actions"])
            remote.close()
        except Exception as e:  # noqa: BLE001 - surfaced below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(n,)) for n in episodes]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors, errors
    for name in episodes:
        for got, want in zip(results[name], expected[name]):
            np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert not np.allclose(results["a"][1], results["b"][1])


def test_reset_control_key_restarts_the_episode(server, tiny_policy):
    cfg = tiny_policy.config
    seq = [fake_policy_observation(cfg, seed=s) for s in (7, 8)]
    remote = RemotePolicy(server.url)
    first = [remote.infer(o)["actions"] for o in seq]
    remote.reset()
    again = [remote.infer(o)["actions"] for o in seq]
    np.testing.assert_allclose(first[1], again[1], rtol=1e-5, atol=1e-5)
    with pytest.raises(RemotePolicyError, match="control/bogus"):
        remote.infer({**seq[0], "control/bogus": True})
    remote.close()


def test_oversized_message_closes_only_that_connection(server, tiny_policy):
    with connect(server.url, open_timeout=10, max_size=None) as ws:
        ws.recv()
        ws.send(b"\0" * (2**20 + 10))
        with pytest.raises(ConnectionClosed) as e:
            ws.recv()
        assert e.value.rcvd.code == 1009
    assert healthz(server.url) == 200
    assert RemotePolicy(server.url).infer(fake_policy_observation(tiny_policy.config))["actions"].shape == (
        16,
        4,
    )


class _Exploding:
    def __init__(self, inner):
        self.inner = inner

    def reset(self):
        self.inner.reset()

    def observe(self, obs):
        self.inner.observe(obs)

    def infer(self, obs):
        if obs["prompt"] == "explode":
            raise RuntimeError("boom in the model")
        return self.inner.infer(obs)


def test_internal_error_sends_text_without_traceback_then_closes(tiny_policy):
    factory = lambda: _Exploding(tiny_policy.new_session())
    with ServerThread(PolicyServer(factory, tiny_policy.metadata, ServerConfig(port=0))) as srv:
        obs = fake_policy_observation(tiny_policy.config)
        with connect(srv.url, open_timeout=10) as ws:
            unpackb(ws.recv())
            ws.send(packb({**obs, "prompt": "explode"}))
            text = ws.recv()
            assert isinstance(text, str) and "boom in the model" in text and "Traceback" not in text
            with pytest.raises(ConnectionClosed) as e:
                ws.recv()
            assert e.value.rcvd.code == 1011
        assert healthz(srv.url) == 200
        assert RemotePolicy(srv.url).infer(obs)["actions"].shape == (16, 4)


def test_non_finite_actions_are_an_error_frame_counted_by_the_server(server, tiny_policy):
    obs = fake_policy_observation(tiny_policy.config)
    before = server.server.stats["nonfinite_actions"]
    with connect(server.url, open_timeout=10) as ws:
        ws.recv()
        ws.send(packb({**obs, "observation/state": np.array([1e25, 0.6, 0.2, 0.5], np.float32)}))
        reply = ws.recv(timeout=60)
        assert isinstance(reply, str) and reply.startswith("error: ") and "non-finite action" in reply
        ws.send(packb(obs))  # the connection stays usable
        assert np.isfinite(unpackb(ws.recv(timeout=60))["actions"]).all()
    assert server.server.stats["nonfinite_actions"] == before + 1


class _NaNSession(_Exploding):
    def infer(self, obs):
        return {"actions": np.full((16, 4), np.nan, np.float32)}


def test_the_server_never_sends_non_finite_numbers_whatever_the_session(tiny_policy):
    factory = lambda: _NaNSession(tiny_policy.new_session())
    with ServerThread(PolicyServer(factory, tiny_policy.metadata, ServerConfig(port=0))) as srv:
        with connect(srv.url, open_timeout=10) as ws:
            ws.recv()
            ws.send(packb(fake_policy_observation(tiny_policy.config)))
            assert "non-finite" in ws.recv(timeout=60)
        assert srv.server.stats["nonfinite_actions"] == 1


def test_amplification_frame_gets_an_error_frame_and_server_stays_responsive(server, tiny_policy):
    n = 2**20 - 5  # just under the fixture's 1 MiB limit: a million empty maps
    with connect(server.url, open_timeout=10, max_size=None) as ws:
        ws.recv()
        ws.send(b"\xdd" + n.to_bytes(4, "big") + b"\x80" * n)
        reply = ws.recv(timeout=10)
        assert isinstance(reply, str) and "limit 256" in reply
        assert healthz(server.url) == 200


def test_idle_connections_free_their_slots_and_503_says_when(tiny_policy):
    cfg = ServerConfig(port=0, max_clients=2, idle_timeout_s=1.5)
    with ServerThread(PolicyServer(tiny_policy.new_session, tiny_policy.metadata, cfg)) as srv:
        idle = [connect(srv.url, open_timeout=10) for _ in range(2)]
        for ws in idle:
            ws.recv()  # metadata; then silence
        with pytest.raises(InvalidStatus) as e:
            connect(srv.url, open_timeout=10)
        response = e.value.response
        assert response.status_code == 503
        assert b"2 of 2" in response.body and b"frees within" in response.body
        assert 1 <= int(response.headers["Retry-After"]) <= 2
        for ws in idle:  # closed by the server once idle for 1.5 s
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
            assert closed.value.rcvd.code == 1000 and "idle" in closed.value.rcvd.reason
        with RemotePolicy(srv.url) as remote:
            assert remote.infer(fake_policy_observation(tiny_policy.config))["actions"].shape == (16, 4)
        assert srv.server.stats["idle_closed"] == 2


def test_half_sent_frame_does_not_hold_a_slot(tiny_policy):
    cfg = ServerConfig(port=0, max_clients=1, idle_timeout_s=1.0)
    with ServerThread(PolicyServer(tiny_policy.new_session, tiny_policy.metadata, cfg)) as srv:
        ws = connect(srv.url, open_timeout=10)
        ws.recv()
        ws.socket.sendall(b"\x82\xfe\x10\x00")  # a binary frame header announcing 4 KiB, then nothing
        with pytest.raises(ConnectionClosed):
            ws.recv(timeout=10)
        with RemotePolicy(srv.url) as remote:
            assert remote.metadata["config_name"] == "tiny"


def test_metadata_and_errors_carry_no_server_paths(tiny_policy, tmp_path):
    class _PathError(_Exploding):
        def infer(self, obs):
            raise FileNotFoundError(f"no such file: {tmp_path}/weights/model.safetensors")

    factory = lambda: _PathError(tiny_policy.new_session())
    assert tiny_policy.metadata["checkpoint"].startswith("/")  # the in-process policy keeps it
    srv = ServerThread(PolicyServer(factory, tiny_policy.metadata, ServerConfig(port=0)))
    with srv, connect(srv.url, open_timeout=10) as ws:
        md = unpackb(ws.recv())
        assert "/" not in md["checkpoint"] and md["checkpoint"]
        ws.send(packb(fake_policy_observation(tiny_policy.config)))
        text = ws.recv(timeout=60)
        assert "FileNotFoundError" in text and "<path>" in text and str(tmp_path) not in text


@pytest.mark.parametrize(
    "field, value",
    [("max_message_bytes", 0), ("max_clients", 0), ("infer_workers", 0), ("api_key", ""),
     ("idle_timeout_s", 0.0), ("handshake_timeout_s", float("nan")), ("port", 70000), ("error_delay_s", -1.0)],
)
def test_server_config_refuses_settings_that_cannot_work(tiny_policy, field, value):
    with pytest.raises(ValueError, match=field):
        PolicyServer(tiny_policy.new_session, tiny_policy.metadata, ServerConfig(**{"port": 0, field: value}))


def test_error_delay_doubles_per_consecutive_error_up_to_a_second():
    assert [error_delay(n, 0.01) for n in range(5)] == [0.0, 0.01, 0.02, 0.04, 0.08]
    assert error_delay(8, 0.01) == 1.0 and error_delay(10**6, 0.01) == 1.0
    assert error_delay(5, 0.0) == 0.0


def test_a_good_frame_after_errors_is_served_normally(server, tiny_policy):
    obs = fake_policy_observation(tiny_policy.config)
    with connect(server.url, open_timeout=10) as ws:
        ws.recv()
        for _ in range(3):
            ws.send(b"\xc1")
            assert ws.recv(timeout=10).startswith("error: ")
        ws.send(packb(obs))
        assert unpackb(ws.recv(timeout=60))["actions"].shape == (16, 4)
