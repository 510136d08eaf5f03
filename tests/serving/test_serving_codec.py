"""msgpack-numpy codec: wire compatibility with openpi-client, refusals, never a stray exception."""

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from openpi_client import msgpack_numpy as openpi_codec

from futureduet.client.codec import (
    OBSERVATION_LIMITS,
    DecodeError,
    DecodeLimits,
    EncodeError,
    packb,
    scan,
    unpackb,
)


def _sample():
    return {
        "observation/image": np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3),
        "observation/state": np.array([0.5, -1.0], np.float32),
        "scalar": np.float32(2.5),
        "prompt": "stack the cups",
        "nested": {"ids": np.array([[1, 2]], np.int64), "flag": True},
    }


def _check(d):
    assert d["observation/image"].dtype == np.uint8 and d["observation/image"].shape == (2, 3, 3)
    np.testing.assert_array_equal(d["observation/image"], _sample()["observation/image"])
    np.testing.assert_array_equal(d["observation/state"], [0.5, -1.0])
    assert d["scalar"] == 2.5 and isinstance(d["scalar"], np.float32)
    assert d["prompt"] == "stack the cups" and d["nested"]["flag"] is True


def test_openpi_client_frames_decode_here_and_ours_decode_there():
    _check(unpackb(openpi_codec.packb(_sample())))
    _check(openpi_codec.unpackb(packb(_sample())))


def test_string_keyed_arrays_are_accepted():
    frame = msgpack.packb(
        {"x": {"__ndarray__": True, "data": np.ones(3, "<f4").tobytes(), "dtype": "<f4", "shape": [3]}}
    )
    np.testing.assert_array_equal(unpackb(frame)["x"], np.ones(3, np.float32))


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"__ndarray__": True, "data": b"\0" * 3, "dtype": "<f4", "shape": [2]}, "needs 8 bytes"),
        ({"__ndarray__": True, "data": b"", "dtype": "|O", "shape": [0]}, "not allowed"),
        ({"__ndarray__": True, "data": b"\0" * 16, "dtype": "<c16", "shape": [1]}, "not allowed"),
        ({"__ndarray__": True, "data": b"", "dtype": "nonsense", "shape": [0]}, "unknown numpy dtype"),
        ({"__ndarray__": True, "data": b"", "dtype": "<f4", "shape": [-1]}, "non-negative"),
        ({"__ndarray__": True, "data": "text", "dtype": "<f4", "shape": [1]}, "raw bytes"),
        ({"__npgeneric__": True, "data": "x", "dtype": "<f4"}, "does not fit"),
        # Python ints: the byte count of a huge declared shape is exact, never a wrapped negative.
        ({"__ndarray__": True, "data": b"", "dtype": "<f4", "shape": [2**62, 2**62]},
         f"needs {2**124 * 4} bytes"),
    ],
)
def test_malformed_arrays_are_decode_errors(bad, message):
    with pytest.raises(DecodeError, match=message):
        unpackb(msgpack.packb({"obs": bad}))


def test_refuses_to_send_object_arrays_and_unknown_types():
    with pytest.raises(EncodeError):
        packb({"x": np.array([object()], dtype=object)})
    with pytest.raises(EncodeError):
        packb({"x": object()})


def test_truncated_and_trailing_frames():
    frame = packb(_sample())
    with pytest.raises(DecodeError):
        unpackb(frame[:-5])
    with pytest.raises(DecodeError):
        unpackb(frame + b"\x01")
    with pytest.raises(DecodeError):
        unpackb("not bytes")


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_decode_or_raise_decode_error(data):
    try:
        unpackb(data)
    except DecodeError:
        pass


N_AMPLIFY = 1_000_000  # the probe's frame shape: one array header, then N one-byte empty maps


@pytest.mark.parametrize(
    "frame, message",
    [
        (b"\xdd" + N_AMPLIFY.to_bytes(4, "big") + b"\x80" * N_AMPLIFY, "list of 1000000 entries"),
        (b"\xdf" + N_AMPLIFY.to_bytes(4, "big") + b"\x01\x80" * N_AMPLIFY, "map of 1000000 entries"),
        (msgpack.packb([[{}] * 200] * 200), "more than 4096 values"),  # narrow but many
        (msgpack.packb([[[[[[[[[1]]]]]]]]]), "deeper than 8 levels"),
        (msgpack.packb({"prompt": "x" * (2**20 + 1)}), "string of 1048577 bytes"),
        (b"\xd4\x01\x00", "extension types are not allowed"),
    ],
)
def test_amplifying_structures_are_refused_before_they_are_built(frame, message):
    with pytest.raises(DecodeError, match=message):
        unpackb(frame, limits=OBSERVATION_LIMITS)


def test_observation_limits_fit_real_observations_and_metadata_fits_the_default(tiny_policy):
    from futureduet.policy.spec import fake_policy_observation

    obs = fake_policy_observation(tiny_policy.config)
    assert set(unpackb(packb(obs), limits=OBSERVATION_LIMITS)) == set(obs)
    assert unpackb(packb(tiny_policy.metadata))["input_spec"] == tiny_policy.metadata["input_spec"]


@settings(max_examples=300, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
                    | st.binary(max_size=8), lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=3), c,
                                                                                               max_size=4)))
def test_scan_accepts_every_well_formed_frame_within_limits(value):
    scan(msgpack.packb(value, use_bin_type=True), DecodeLimits())
