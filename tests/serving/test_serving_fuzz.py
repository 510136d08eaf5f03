"""Bounded fuzzing of the websocket server (loopback only): >= 2,000 frames of malformed msgpack,
amplification structures, wrong keys/shapes/dtypes, NaN/inf and out-of-range values, oversize
frames and text frames, with idle and half-sent connections open beside the fuzzing client.

Asserted: every frame gets an answer (an error text frame or a reply) and only an oversize frame
closes its connection; no reply holds a traceback, a file path or a non-finite number; afterwards
the server is up, answers a valid request within 1 s, and its process grew < 100 MB of RSS."""

import re

import msgpack
import numpy as np
import psutil
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from futureduet.client.codec import packb, unpackb
from futureduet.client.remote import healthz
from futureduet.configs import get_config
from futureduet.policy.spec import fake_policy_observation
from futureduet.serving.server import PolicyServer, ServerConfig, ServerThread

MAX_BYTES = 2**20
FRAMES_PER_EXAMPLE = 8
EXAMPLES = 260  # 2,080 frames
IDLE_TIMEOUT_S = 4.0
KEYS = ["observation/image", "observation/wrist_image", "observation/state", "prompt", "control/reset",
        "control/observe_only", "control/bogus", "junk"]
_VALID = fake_policy_observation(get_config("tiny"))
# An absolute path of two or more parts (observation keys such as "observation/image" do not start
# with a slash); file names of Python sources.
_PATH = re.compile(r"(?<![\w/])(?:/[\w.-]+){2,}|\.py\b|site-packages")

# ---------------------------------------------------------------------------------- strategies
leaf = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=40),
)
fake_array = st.fixed_dictionaries(
    {
        "__ndarray__": st.one_of(st.just(True), leaf),
        "data": st.one_of(st.binary(max_size=64), leaf),
        "dtype": st.one_of(st.sampled_from(["|u1", "<f4", "<f8", "|O", "<c8", "V8", "<U3", "bogus"]), leaf),
        "shape": st.one_of(st.lists(st.integers(-3, 2**62), max_size=4), leaf),
    }
)
value = st.recursive(
    leaf | fake_array,
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
    max_leaves=8,
)
real_array = st.builds(
    lambda shape, dtype: np.zeros(shape, dtype),
    st.lists(st.integers(0, 70), min_size=0, max_size=3),  # up to 2.7 MB: some frames are oversize
    st.sampled_from([np.uint8, np.float32, np.float64, np.int32, np.bool_]),
)
# States a robot never sends: NaN, inf, and finite values that overflow normalisation or the model.
odd_state = st.lists(
    st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True), st.sampled_from([1e25, -3e38, 3e38, 1e-45])),
    min_size=4, max_size=4,
).map(lambda v: np.array(v, np.float32))
near_valid = st.one_of(
    st.tuples(st.sampled_from(KEYS), value | real_array).map(lambda kv: packb({**_VALID, kv[0]: kv[1]})),
    odd_state.map(lambda s: packb({**_VALID, "observation/state": s})),
    st.text(min_size=1990, max_size=2010).map(lambda p: packb({**_VALID, "prompt": p})),  # the prompt limit
)


def _amplifier(kind: str, n: int) -> bytes:
    head = {"list": b"\xdd", "map": b"\xdf"}[kind] + n.to_bytes(4, "big")
    return head + (b"\x80" * n if kind == "list" else b"\x01\x80" * n)


amplifying = st.one_of(
    st.builds(_amplifier, st.sampled_from(["list", "map"]), st.integers(257, MAX_BYTES // 2 - 8)),
    st.integers(2, 40).map(lambda k: msgpack.packb([[[{}] * k] * 40] * 40)),  # narrow, many values
    st.integers(9, 200).map(lambda d: b"\x91" * d + b"\x01"),  # deep nesting
    st.integers(2, 1000).map(lambda n: b"\xdb" + (2**31).to_bytes(4, "big") + b"x" * n),  # lying length
)
oversize = st.integers(1, 4096).map(lambda extra: ("oversize", b"\x00" * (MAX_BYTES + extra)))
message = st.one_of(
    near_valid.map(lambda b: ("binary", b)),
    amplifying.map(lambda b: ("binary", b)),
    st.binary(max_size=300).map(lambda b: ("binary", b)),
    value.map(lambda v: ("binary", msgpack.packb(v, use_bin_type=True))),
    st.dictionaries(st.sampled_from(KEYS), value | real_array, max_size=6).map(lambda d: ("binary", packb(d))),
    st.text(max_size=50).map(lambda t: ("text", t)),
    oversize,
)


# ---------------------------------------------------------------------------------- helpers
def _numbers_finite(obj) -> bool:
    if isinstance(obj, np.ndarray):
        return obj.dtype.kind not in "fc" or bool(np.isfinite(obj).all())
    if isinstance(obj, (float, np.floating)):
        return bool(np.isfinite(obj))
    if isinstance(obj, dict):
        return all(_numbers_finite(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_numbers_finite(v) for v in obj)
    return True


def _check_reply(reply) -> None:
    if isinstance(reply, str):
        assert reply.startswith("error: ") and "\n" not in reply, reply[:300]
        assert "Traceback" not in reply and not _PATH.search(reply), reply[:300]
    else:
        out = unpackb(reply)
        assert _numbers_finite(out), out
        assert set(out) <= {"actions", "observed", "server_timing"}, sorted(out)


class _Fuzzer:
    def __init__(self, url: str):
        self.url, self.conn, self.frames, self.closed_on_oversize = url, None, 0, 0

    def ws(self):
        if self.conn is None:
            self.conn = connect(self.url, open_timeout=10, max_size=None)
            self.conn.recv()  # metadata
        return self.conn

    def send(self, kind: str, payload) -> None:
        conn = self.ws()
        self.frames += 1
        size = len(payload.encode() if isinstance(payload, str) else payload)
        kind = "oversize" if size > MAX_BYTES else kind
        try:
            conn.send(payload)
            reply = conn.recv(timeout=60)
        except ConnectionClosed as e:
            self.conn = None
            if kind == "oversize" and e.rcvd is not None and e.rcvd.code == 1009:
                self.closed_on_oversize += 1
                return
            if e.rcvd is not None and e.rcvd.code == 1000 and "idle" in e.rcvd.reason:
                return  # a hypothesis pause outlasted the idle timeout: not a finding
            pytest.fail(f"the server closed the connection on a {kind} frame: {e}")
        _check_reply(reply)


@pytest.fixture(scope="module")
def fuzz_server(tiny_policy):
    # error_delay_s=0: the fuzzer sends error after error, and the garbage throttle would make 2,000
    # frames take half an hour; what is fuzzed is the refusal path itself.
    cfg = ServerConfig(port=0, max_message_bytes=MAX_BYTES, max_clients=8, idle_timeout_s=IDLE_TIMEOUT_S,
                       error_delay_s=0.0)
    with ServerThread(PolicyServer(tiny_policy.new_session, tiny_policy.metadata, cfg)) as thread:
        yield thread


@pytest.fixture(scope="module")
def fuzzer(fuzz_server):
    f = _Fuzzer(fuzz_server.url)
    f.send("binary", packb(_VALID))  # warm-up: model, prompt cache, codec paths
    f.rss_before = psutil.Process().memory_info().rss
    # Slot holders beside the fuzzing client: silent ones and one stuck inside a half-sent frame.
    f.idle = [connect(fuzz_server.url, open_timeout=10) for _ in range(3)]
    for c in f.idle:
        c.recv()
    f.idle[0].socket.sendall(b"\x82\xfe\x10\x00")
    yield f
    for c in f.idle:
        c.close()
    if f.conn is not None:
        f.conn.close()


# ---------------------------------------------------------------------------------- tests
@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large, HealthCheck.large_base_example])
@given(batch=st.lists(message, min_size=FRAMES_PER_EXAMPLE, max_size=FRAMES_PER_EXAMPLE))
def test_fuzzed_frames_get_clean_answers(fuzzer, batch):
    for kind, payload in batch:
        fuzzer.send(kind, payload)


def test_after_fuzzing_the_server_is_up_lean_and_prompt(fuzz_server, fuzzer, tiny_policy):
    assert fuzzer.frames >= 2000
    stats = fuzz_server.server.stats  # one run: 2,081 frames, 1,669 input errors, 91 non-finite, 149 oversize
    assert stats["input_errors"] >= 1000 and stats["nonfinite_actions"] >= 1 and fuzzer.closed_on_oversize >= 1
    assert healthz(fuzz_server.url) == 200
    for c in fuzzer.idle:  # the idle and half-sent connections lost their slots
        with pytest.raises(ConnectionClosed):
            c.recv(timeout=IDLE_TIMEOUT_S + 5)
    assert stats["idle_closed"] >= 3 and stats["internal_errors"] == 0
    with connect(fuzz_server.url, open_timeout=10) as ws:
        ws.recv()
        ws.send(packb(fake_policy_observation(tiny_policy.config, seed=5)))
        reply = ws.recv(timeout=1.0)  # liveness: a valid request is answered within 1 s
        assert np.isfinite(unpackb(reply)["actions"]).all()
    grown_mb = (psutil.Process().memory_info().rss - fuzzer.rss_before) / 2**20
    assert grown_mb < 100, f"RSS grew {grown_mb:.0f} MB while fuzzing"
