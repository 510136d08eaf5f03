"""msgpack-numpy frames, wire-compatible with openpi-client's `openpi_client.msgpack_numpy`.

Format (the openpi convention):
- an ndarray is the map {"__ndarray__": True, "data": <raw bytes, C order>, "dtype": dtype.str,
  "shape": [d0, d1, ...]};
- a numpy scalar is {"__npgeneric__": True, "data": <python value>, "dtype": dtype.str}.
openpi-client writes these map keys as msgpack *bin* (Python bytes); other implementations write
them as *str*. Both are accepted on decode; this encoder writes bytes keys like openpi-client, so
its own unpacker reads our frames.

Safety: nothing is ever unpickled. Object, void (structured) and complex dtypes are refused in both
directions, as are byte counts that do not match the declared shape, non-integer shapes and
absurd dimension counts. Every failure on decode is a `DecodeError` with a plain message, which the
server turns into an error frame.

Amplification: msgpack spends one byte on an empty map or list, which Python turns into a ~60-200
byte object, so a few MB of frame could cost GBs and seconds. Before msgpack builds anything,
`scan` walks the frame's headers (O(1) per object: string and binary bodies are skipped) and
refuses more objects, deeper nesting, wider containers or longer strings than `DecodeLimits`
allow; msgpack's own `max_*_len` limits are set to the same bounds as a second line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

# Dtype kinds allowed on the wire: bool, signed/unsigned int, float, unicode and bytes strings.
_ALLOWED_KINDS = frozenset("biufUS")
_MAX_NDIM = 8


class DecodeError(ValueError):
    """A frame that is not valid msgpack-numpy; the message says what was wrong."""


@dataclass(frozen=True)
class DecodeLimits:
    """Bounds on the structure of one frame (checked before any Python object is built).

    The default fits server metadata (a nested dict of configs, a few hundred objects); the server
    decodes observations with `OBSERVATION_LIMITS`, which is far above what any observation needs
    (a dozen keys, each array a 4-entry map with a shape list of at most 8 entries)."""

    max_objects: int = 100_000  # every value, key and container counts one
    max_depth: int = 32
    max_container_len: int = 10_000  # entries of one list, or pairs of one map
    max_str_bytes: int = 1 << 20  # one UTF-8 string (binary bodies are bounded by the frame size)


OBSERVATION_LIMITS = DecodeLimits(max_objects=4096, max_depth=8, max_container_len=256, max_str_bytes=1 << 20)


class EncodeError(ValueError):
    """A value this codec refuses to put on the wire."""


# ----------------------------------------------------------------------------- encode
def _default(obj: Any) -> Any:
    if isinstance(obj, (np.ndarray, np.generic)):
        if obj.dtype.kind not in _ALLOWED_KINDS:
            raise EncodeError(f"cannot send numpy dtype {obj.dtype} (object/void/complex are not allowed)")
        if isinstance(obj, np.ndarray):
            return {
                b"__ndarray__": True,
                b"data": np.ascontiguousarray(obj).tobytes(),
                b"dtype": obj.dtype.str,
                b"shape": list(obj.shape),
            }
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise EncodeError(f"cannot send a value of type {type(obj).__name__}")


def packb(obj: Any) -> bytes:
    """Encode a (nested) dict/list of numbers, strings and numpy values."""
    try:
        return msgpack.packb(obj, default=_default, use_bin_type=True)
    except EncodeError:
        raise
    except (TypeError, ValueError, OverflowError) as e:
        raise EncodeError(str(e)) from None


# ----------------------------------------------------------------------------- decode
def _get(d: dict, name: str) -> Any:
    if name in d:
        return d[name]
    return d.get(name.encode())


def _has(d: dict, name: str) -> bool:
    return name in d or name.encode() in d


def _dtype(value: Any) -> np.dtype:
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    if not isinstance(value, str):
        raise DecodeError(f"array dtype must be a string such as '<f4', got {type(value).__name__}")
    try:
        dt = np.dtype(value)
    except (TypeError, ValueError):
        raise DecodeError(f"unknown numpy dtype {value!r}") from None
    if dt.kind not in _ALLOWED_KINDS or dt.hasobject or dt.fields is not None:
        raise DecodeError(f"numpy dtype {value!r} is not allowed (object/void/complex)")
    return dt


def _shape(value: Any) -> tuple[int, ...]:
    if not isinstance(value, (list, tuple)) or len(value) > _MAX_NDIM:
        raise DecodeError(f"array shape must be a list of at most {_MAX_NDIM} integers")
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value):
        raise DecodeError(f"array shape must hold non-negative integers, got {list(value)!r}")
    return tuple(value)


def _object_hook(d: dict) -> Any:
    if _has(d, "__ndarray__"):
        data = _get(d, "data")
        if not isinstance(data, (bytes, bytearray)):
            raise DecodeError("array 'data' must be raw bytes")
        dt = _dtype(_get(d, "dtype"))
        shape = _shape(_get(d, "shape"))
        expected = math.prod(shape) * dt.itemsize  # Python ints: a huge declared shape cannot wrap
        if expected != len(data):
            raise DecodeError(
                f"array of shape {list(shape)} and dtype {dt.str} needs {expected} bytes, got {len(data)}"
            )
        # A read-only view over the frame's bytes: no copy, and nobody can mutate the frame.
        return np.frombuffer(data, dtype=dt).reshape(shape)
    if _has(d, "__npgeneric__"):
        dt = _dtype(_get(d, "dtype"))
        try:
            return dt.type(_get(d, "data"))
        except (TypeError, ValueError, OverflowError):
            raise DecodeError(f"numpy scalar value does not fit dtype {dt.str}") from None
    return d


def unpackb(data: bytes, *, limits: DecodeLimits = DecodeLimits()) -> Any:
    """Decode one frame. Raises `DecodeError` on anything malformed or beyond `limits` (never another
    exception)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError(f"expected a binary frame, got {type(data).__name__}")
    scan(data, limits)
    n = limits.max_container_len
    try:
        return msgpack.unpackb(
            data,
            object_hook=_object_hook,
            raw=False,
            strict_map_key=False,
            use_list=True,
            max_ext_len=0,
            max_str_len=limits.max_str_bytes,
            max_bin_len=len(data),
            max_array_len=n,
            max_map_len=n,
        )
    except DecodeError:
        raise
    except msgpack.ExtraData:
        raise DecodeError("frame holds more than one msgpack object") from None
    except (msgpack.UnpackException, ValueError, TypeError, OverflowError, MemoryError) as e:
        raise DecodeError(f"not a valid msgpack frame ({type(e).__name__})") from None
    except Exception as e:  # noqa: BLE001 - msgpack may raise odd errors on adversarial input
        raise DecodeError(f"not a valid msgpack frame ({type(e).__name__})") from None


# ----------------------------------------------------------------------------- structure scan
# Header byte -> (kind, size of the length field or of the fixed-size value). Kinds: "v" a scalar
# of that many bytes after the header, "s"/"b" a str/bin whose length field has that many bytes,
# "a"/"m" an array/map whose count field has that many bytes, "x" an extension (refused).
_HEADERS: dict[int, tuple[str, int]] = {
    0xC0: ("v", 0), 0xC2: ("v", 0), 0xC3: ("v", 0),
    0xC4: ("b", 1), 0xC5: ("b", 2), 0xC6: ("b", 4),
    0xC7: ("x", 0), 0xC8: ("x", 0), 0xC9: ("x", 0),
    0xCA: ("v", 4), 0xCB: ("v", 8),
    0xCC: ("v", 1), 0xCD: ("v", 2), 0xCE: ("v", 4), 0xCF: ("v", 8),
    0xD0: ("v", 1), 0xD1: ("v", 2), 0xD2: ("v", 4), 0xD3: ("v", 8),
    0xD4: ("x", 0), 0xD5: ("x", 0), 0xD6: ("x", 0), 0xD7: ("x", 0), 0xD8: ("x", 0),
    0xD9: ("s", 1), 0xDA: ("s", 2), 0xDB: ("s", 4),
    0xDC: ("a", 2), 0xDD: ("a", 4), 0xDE: ("m", 2), 0xDF: ("m", 4),
}


def scan(data: bytes | bytearray | memoryview, limits: DecodeLimits) -> None:
    """Check the frame's structure against `limits` without building it; `DecodeError` if not."""
    buf = memoryview(data).cast("B") if isinstance(data, memoryview) else data
    end = len(buf)
    pos = 0
    objects = 0
    pending = [1]  # values still to read at each open nesting level; the frame is one value

    def _truncated() -> DecodeError:
        return DecodeError("not a valid msgpack frame (truncated)")

    while pending:
        if pending[-1] == 0:
            pending.pop()
            continue
        pending[-1] -= 1
        objects += 1
        if objects > limits.max_objects:
            raise DecodeError(f"frame holds more than {limits.max_objects} values")
        if pos >= end:
            raise _truncated()
        b = buf[pos]
        pos += 1
        if b <= 0x7F or b >= 0xE0:  # positive / negative fixint
            continue
        if b <= 0x8F:
            kind, count = "m", b & 0x0F
        elif b <= 0x9F:
            kind, count = "a", b & 0x0F
        elif b <= 0xBF:
            kind, count = "s", b & 0x1F
        else:
            entry = _HEADERS.get(b)
            if entry is None:  # 0xC1 is never used
                raise DecodeError(f"not a valid msgpack frame (reserved byte 0x{b:02x})")
            kind, width = entry
            if kind == "x":
                raise DecodeError("msgpack extension types are not allowed")
            if kind == "v":
                pos += width
                if pos > end:
                    raise _truncated()
                continue
            if pos + width > end:
                raise _truncated()
            count = int.from_bytes(buf[pos : pos + width], "big")
            pos += width
        if kind in ("s", "b"):
            if kind == "s" and count > limits.max_str_bytes:
                raise DecodeError(f"frame holds a string of {count} bytes (limit {limits.max_str_bytes})")
            pos += count
            if pos > end:
                raise _truncated()
            continue
        if count > limits.max_container_len:
            what = "map" if kind == "m" else "list"
            raise DecodeError(f"frame holds a {what} of {count} entries (limit {limits.max_container_len})")
        if count:
            if len(pending) > limits.max_depth:  # pending[0] is the frame itself, not a container
                raise DecodeError(f"frame nests deeper than {limits.max_depth} levels")
            pending.append(2 * count if kind == "m" else count)
    if pos != end:
        raise DecodeError("frame holds more than one msgpack object")
