"""Input validation at the edge: every observation is checked against the policy's input spec.

An input spec is the `metadata["input_spec"]` dict a `Policy` publishes:

    {"observation/image": {"shape": [64, 64, 3], "dtype": "uint8"},
     "observation/state": {"shape": [4], "dtype": "float32"},
     "prompt": {"shape": [], "dtype": "str"}}

Rules (the same for every client):
- every spec key must be present; extra keys are ignored, except the `control/*` keys, which
  must be booleans;
- arrays must be numpy arrays of exactly the spec's shape; a `null` (None) entry in a spec shape
  accepts any size >= 1 on that axis (an empty image has nothing to resize);
- `uint8` arrays must be uint8 (float images are a classic bug: [0, 1] vs [0, 255]); `float32`
  arrays accept any floating dtype (a float64 state from a simulator is cast) but never ints,
  bools or strings; floating values must be finite;
- `str` entries accept a Python str (or a numpy str scalar / 0-d str array) of at most the
  entry's `max_chars` characters when the spec sets it (text encoding cost grows with length).
A failure raises `ObservationError` naming the key with the expected and received shape/dtype;
the server sends that message as an error frame and keeps serving.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

CONTROL_PREFIX = "control/"
CONTROL_KEYS = ("control/reset", "control/observe_only")


class ObservationError(ValueError):
    """An observation that does not match the input spec."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


class NonFiniteActionsError(ValueError):
    """A policy produced NaN/inf actions; it raises this instead of returning them (the server
    answers an error frame, counts it and keeps the connection)."""


@dataclass(frozen=True)
class _Received:
    shape: Any
    dtype: str

    def __str__(self) -> str:
        return f"shape {self.shape} dtype {self.dtype}"


def _describe(value: Any) -> _Received:
    if isinstance(value, np.ndarray):
        return _Received(list(value.shape), str(value.dtype))
    if isinstance(value, np.generic):
        return _Received([], str(value.dtype))
    if isinstance(value, str):
        return _Received([], "str")
    if isinstance(value, (list, tuple)):
        return _Received(
            f"a {type(value).__name__} of length {len(value)}", "python list (send a numpy array)"
        )
    return _Received([], type(value).__name__)


def _fmt_expected(entry: Mapping[str, Any]) -> str:
    shape = ", ".join(">=1" if s is None else str(int(s)) for s in entry.get("shape", []))
    return f"shape [{shape}] dtype {entry['dtype']}"


def _shape_matches(shape: tuple[int, ...], spec_shape: list) -> bool:
    if len(shape) != len(spec_shape):
        return False
    return all((d >= 1) if s is None else int(s) == d for s, d in zip(spec_shape, shape))


def _as_text(value: Any) -> str | None:
    if isinstance(value, str):
        return value
    if isinstance(value, np.str_):
        return str(value)
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind == "U":
        return str(value[()])
    return None


def _check_array(key: str, value: Any, entry: Mapping[str, Any]) -> np.ndarray:
    want = entry["dtype"]
    got = _describe(value)
    mismatch = f"expected {_fmt_expected(entry)}, received {got}"
    if not isinstance(value, np.ndarray):
        raise ObservationError(key, mismatch)
    if want == "uint8":
        if value.dtype != np.uint8:
            raise ObservationError(key, mismatch)
    elif want in ("float32", "float64"):
        if value.dtype.kind != "f":
            raise ObservationError(key, mismatch)
    else:
        raise ObservationError(key, f"the input spec names an unsupported dtype {want!r}")
    if not _shape_matches(value.shape, list(entry.get("shape", []))):
        raise ObservationError(key, mismatch)
    if value.dtype.kind == "f":
        finite = np.isfinite(value)
        if not finite.all():
            bad = int(value.size - finite.sum())
            raise ObservationError(key, f"holds {bad} non-finite value(s) (NaN or inf)")
        value = value.astype(np.dtype(want), copy=False)
    return value


def validate_observation(obs: Any, input_spec: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Check `obs` against `input_spec`; return a clean dict (spec keys + control keys only).

    Floating arrays come back cast to the spec's float dtype; nothing else is copied.
    """
    if not isinstance(obs, dict):
        raise ObservationError(
            "<message>", f"expected a map of observation keys, received {_describe(obs).dtype}"
        )
    bad_keys = [k for k in obs if not isinstance(k, str)]
    if bad_keys:
        raise ObservationError("<message>", f"observation keys must be strings, received {bad_keys[:3]!r}")
    clean: dict[str, Any] = {}
    for key in obs:
        if key.startswith(CONTROL_PREFIX):
            if key not in CONTROL_KEYS:
                raise ObservationError(key, f"unknown control key; known: {list(CONTROL_KEYS)}")
            if not isinstance(obs[key], (bool, np.bool_)):
                raise ObservationError(key, f"expected a boolean, received {_describe(obs[key])}")
            clean[key] = bool(obs[key])
    observe_only = clean.get("control/observe_only", False)
    missing = [k for k in input_spec if k not in obs and not (observe_only and k == "prompt")]
    if missing:
        raise ObservationError(
            missing[0],
            f"missing (expected {_fmt_expected(input_spec[missing[0]])}); required keys: {list(input_spec)}",
        )
    for key, entry in input_spec.items():
        if key not in obs:
            continue
        value = obs[key]
        if entry["dtype"] == "str":
            text = _as_text(value)
            if text is None:
                raise ObservationError(key, f"expected a string, received {_describe(value)}")
            limit = entry.get("max_chars")
            if limit is not None and len(text) > int(limit):
                raise ObservationError(key, f"{len(text)} characters; the limit is {int(limit)}")
            clean[key] = text
        else:
            clean[key] = _check_array(key, value, entry)
    return clean


def check_input_spec(input_spec: Any) -> dict[str, dict[str, Any]]:
    """Sanity-check a spec (the policy's, or one read from server metadata)."""
    if not isinstance(input_spec, dict) or not input_spec:
        raise ValueError("input_spec must be a non-empty dict of key -> {shape, dtype}")
    for key, entry in input_spec.items():
        if not isinstance(entry, dict) or "dtype" not in entry or "shape" not in entry:
            raise ValueError(f"input_spec[{key!r}] must have 'shape' and 'dtype'")
        if entry["dtype"] not in ("uint8", "float32", "float64", "str"):
            raise ValueError(f"input_spec[{key!r}] has unsupported dtype {entry['dtype']!r}")
    return dict(input_spec)
