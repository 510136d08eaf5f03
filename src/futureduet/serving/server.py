"""openpi-compatible websocket policy server.

Protocol (what openpi-client's `WebsocketClientPolicy` and LIBERO/RoboTwin clients expect):
1. On connect the server sends one binary frame: the msgpack-numpy metadata dict (the policy's
   `metadata`: input spec, action shape, replan interval, config name, ...).
2. Then, per request: the client sends an observation dict (binary msgpack-numpy frame); the
   server replies with the policy's output (`{"actions": float32 (H, A)}`) plus
   `server_timing = {"infer_ms": ..., "queue_ms": ..., "prev_total_ms": ...}` (infer_ms: time in
   the policy; queue_ms: time waiting for an inference worker while other clients' chunks are
   computed; prev_total_ms: receive-to-send time of this connection's previous request, absent
   on the first).
3. A request that cannot be served gets a TEXT frame `"error: <key>: expected ..., received ..."`
   (openpi-client raises it as RuntimeError). Input errors keep the connection open, and so does a
   chunk that came out non-finite (never sent: an error frame instead, counted in `stats` and
   logged); an internal error of the policy also sends a text frame (no traceback and no file path;
   those go to the server log) and then closes the connection with 1011, as openpi does, because
   the session state is no longer trusted.
HTTP `GET /healthz` answers 200 "OK". With an API key every other request must carry
`Authorization: Api-Key <key>` or is refused with 401 before the websocket handshake.

FutureDuet extensions (optional, ignored by plain openpi clients): `control/reset: True` starts a
new episode before this observation; `control/observe_only: True` records the observation in the
episode history without planning (reply `{"observed": True, "server_timing": ...}`), so a client
that executes a chunk can still feed every frame to the wrist history.

Limits (docs/deployment.md, "Limits and failure behaviour"): frames above `max_message_bytes`
close that connection (1009); frames are decoded off the event loop under `decode_limits`, which
bound the object count, nesting, container width and string length before msgpack builds anything;
a connection that sends nothing for `idle_timeout_s` is closed (1000) so idle or half-sent
connections cannot hold `max_clients` slots; websocket pings drop dead peers; the HTTP handshake
must finish within `handshake_timeout_s`. A handshake beyond `max_clients` gets 503 with a
`Retry-After` header and the time until the earliest slot can free. A connection that keeps
sending frames that fail is read ever more slowly (`error_delay_s`, doubling up to 1 s).

Sessions: each connection gets its own policy session from `session_factory()` (fresh episode
history, shared model weights), so clients never see each other's state. A session starts as
query-only (the history contract in `metadata["history_contract"]`, docs/deployment.md) until its
client sends a control key. Inference runs in a
small thread pool (`infer_workers`, default 1: on a CPU the model already uses every core), so
the event loop keeps answering /healthz, handshakes and bad frames while a chunk is computed.
"""

from __future__ import annotations

import asyncio
import hmac
import http
import logging
import math
import re
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from futureduet.client.codec import OBSERVATION_LIMITS, DecodeError, DecodeLimits, packb, unpackb
from futureduet.policy.validation import NonFiniteActionsError, ObservationError, validate_observation

log = logging.getLogger("futureduet.serving")

DEFAULT_MAX_MESSAGE_BYTES = 32 * 1024 * 1024  # a few 1080p frames; openpi sends 224x224 images


class PolicySession(Protocol):
    """What the server needs from one connection's policy (futureduet.policy.Policy fits)."""

    def reset(self) -> None: ...

    def infer(self, obs: dict) -> dict: ...

    def observe(self, obs: dict) -> None: ...


@dataclass(frozen=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8000
    api_key: str | None = None
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    max_clients: int = 64
    infer_workers: int = 1
    # A client between episodes (a LIBERO env rebuild takes up to ~30 s on a CPU) stays well
    # inside a minute; a silent or half-sent connection frees its slot after it.
    idle_timeout_s: float = 60.0
    handshake_timeout_s: float = 10.0
    ping_interval_s: float | None = 20.0  # the loop answers pings while a worker thread infers
    ping_timeout_s: float | None = 20.0
    # After an error frame the connection's next frame is read only after error_delay(n) seconds
    # (n: consecutive errors): one mistake costs 10 ms, a client that only sends garbage is slowed
    # to one frame per second instead of taking the event loop and the GIL from the others. 0: off.
    error_delay_s: float = 0.01
    decode_limits: DecodeLimits = OBSERVATION_LIMITS

    def validate(self) -> ServerConfig:
        """`ValueError` naming the first setting that cannot work."""
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {self.port}")
        if self.api_key is not None and not self.api_key:
            raise ValueError("api_key is empty (leave it out to serve without a key)")
        for name in ("max_message_bytes", "max_clients", "infer_workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (math.isfinite(self.error_delay_s) and self.error_delay_s >= 0):
            raise ValueError(f"error_delay_s must be >= 0 seconds, got {self.error_delay_s}")
        for name in ("idle_timeout_s", "handshake_timeout_s", "ping_interval_s", "ping_timeout_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {v}")
        return self


# Absolute POSIX or Windows paths in an exception message: the client must not learn the server's
# file layout (the server log keeps the full message).
_PATH_RE = re.compile(r"(?<![\w/])(?:/[^\s'\"(),:;]+){2,}|[A-Za-z]:\\[^\s'\"]+")


def _scrub(text: str) -> str:
    return _PATH_RE.sub("<path>", text)


def error_delay(consecutive_errors: int, base_s: float, cap_s: float = 1.0) -> float:
    """Seconds to wait before reading a connection's next frame: doubles per consecutive error."""
    if consecutive_errors < 1 or base_s <= 0:
        return 0.0
    return min(cap_s, base_s * 2.0 ** min(consecutive_errors - 1, 30))


def _has_nonfinite(obj: Any) -> bool:
    if isinstance(obj, np.ndarray):
        return obj.dtype.kind in "fc" and not np.isfinite(obj).all()
    if isinstance(obj, (float, np.floating)):
        return not math.isfinite(obj)
    if isinstance(obj, dict):
        return any(_has_nonfinite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return any(_has_nonfinite(v) for v in obj)
    return False


class PolicyServer:
    """Serve `session_factory()` policies over the openpi websocket protocol."""

    def __init__(self, session_factory: Callable[[], PolicySession], metadata: dict, config: ServerConfig):
        self._factory = session_factory
        self._metadata = dict(metadata)
        if isinstance(self._metadata.get("checkpoint"), str):  # its name only, not the server's layout
            self._metadata["checkpoint"] = re.split(r"[\\/]", self._metadata["checkpoint"].rstrip("/\\"))[-1]
        self._spec = self._metadata["input_spec"]
        self._metadata_frame = packb(self._metadata)
        self.config = config.validate()
        self._executor = ThreadPoolExecutor(max_workers=config.infer_workers, thread_name_prefix="infer")
        # Decoding and validation run here, not on the event loop nor behind the inference queue.
        self._decoder = ThreadPoolExecutor(max_workers=2, thread_name_prefix="decode")
        self._active = 0
        self._idle_since: dict[ServerConnection, float] = {}  # connection -> waiting for a frame since
        self.stats = {"input_errors": 0, "nonfinite_actions": 0, "idle_closed": 0, "internal_errors": 0}
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.port: int | None = None
        self.ready = threading.Event()

    # ------------------------------------------------------------------ HTTP side
    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        path = request.path.split("?", 1)[0]
        if path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        key = self.config.api_key
        if key is not None:
            given = request.headers.get("Authorization", "")
            if not hmac.compare_digest(given.encode(), f"Api-Key {key}".encode()):
                log.warning("refused %s: missing or wrong API key", connection.remote_address)
                return connection.respond(
                    http.HTTPStatus.UNAUTHORIZED, "missing or wrong 'Authorization: Api-Key'\n"
                )
        if self._active >= self.config.max_clients:
            wait = self._seconds_until_a_slot_frees()
            log.warning("refused %s: %d of %d clients connected", connection.remote_address,
                        self._active, self.config.max_clients)
            when = (f"a slot frees within {wait} s (idle connections close after "
                    f"{self.config.idle_timeout_s:g} s)") if wait is not None else \
                "a slot frees when a client disconnects (every client is busy)"
            response = connection.respond(
                http.HTTPStatus.SERVICE_UNAVAILABLE,
                f"too many clients ({self._active} of {self.config.max_clients}); {when}\n",
            )
            response.headers["Retry-After"] = str(wait if wait is not None else 1)
            return response
        return None

    def _seconds_until_a_slot_frees(self) -> int | None:
        """Whole seconds until the longest-waiting idle connection reaches the idle timeout."""
        if not self._idle_since:
            return None
        oldest = min(self._idle_since.values())
        return max(1, math.ceil(oldest + self.config.idle_timeout_s - time.monotonic()))

    # ------------------------------------------------------------------ websocket side
    async def _handler(self, ws: ServerConnection) -> None:
        self._active += 1
        peer = ws.remote_address
        log.info("client connected: %s (%d active)", peer, self._active)
        try:
            session = await asyncio.get_running_loop().run_in_executor(self._executor, self._factory)
            # A connection is a plain openpi client until it uses an extension: it sends one frame
            # per replan_steps executed actions and never resets (policy/history.py).
            if hasattr(session, "expect_query_only"):
                session.expect_query_only()
            await ws.send(self._metadata_frame)
            await self._serve_session(ws, session)
        except ConnectionClosed:
            pass
        finally:
            self._active -= 1
            log.info("client disconnected: %s (%d active)", peer, self._active)

    async def _recv(self, ws: ServerConnection) -> Any:
        """The next frame, or None after closing a connection idle for `idle_timeout_s`."""
        self._idle_since[ws] = time.monotonic()
        try:
            return await asyncio.wait_for(ws.recv(), self.config.idle_timeout_s)
        except TimeoutError:
            self.stats["idle_closed"] += 1
            log.info("closing %s: no frame for %g s", ws.remote_address, self.config.idle_timeout_s)
            # A peer stuck inside a half-sent frame cannot read our close frame: do not wait the
            # default 10 s close handshake before freeing the slot.
            ws.close_timeout = 1.0
            await ws.close(code=1000, reason=f"idle for {self.config.idle_timeout_s:g} s")
            return None
        finally:
            self._idle_since.pop(ws, None)

    async def _serve_session(self, ws: ServerConnection, session: PolicySession) -> None:
        loop = asyncio.get_running_loop()
        prev_total_ms: float | None = None
        errors = 0  # consecutive error frames sent to this connection
        while True:
            if errors:
                await asyncio.sleep(error_delay(errors, self.config.error_delay_s))
            frame = await self._recv(ws)
            if frame is None:
                return
            start = time.perf_counter()
            errors += 1  # until a reply goes out
            try:
                obs = await loop.run_in_executor(self._decoder, self._parse, frame)
            except (DecodeError, ObservationError) as e:
                self.stats["input_errors"] += 1
                await ws.send(f"error: {e}")
                continue
            try:
                reply, infer_ms = await loop.run_in_executor(self._executor, self._run, session, obs)
                if _has_nonfinite(reply):  # also for sessions other than futureduet's Policy
                    raise NonFiniteActionsError("the policy produced non-finite actions; no actions were sent")
                # infer_ms: time inside the policy; queue_ms: waiting for a free inference worker.
                queue_ms = (time.perf_counter() - start) * 1000.0 - infer_ms
                reply["server_timing"] = {"infer_ms": infer_ms, "queue_ms": max(0.0, queue_ms)}
                if prev_total_ms is not None:
                    reply["server_timing"]["prev_total_ms"] = prev_total_ms
                payload = packb(reply)
            except ObservationError as e:  # raised by the policy's own checks (normalised state)
                self.stats["input_errors"] += 1
                await ws.send(f"error: {e}")
                continue
            except NonFiniteActionsError as e:
                self.stats["nonfinite_actions"] += 1
                log.warning("refused to send non-finite actions to %s (%d so far): %s",
                            ws.remote_address, self.stats["nonfinite_actions"], e)
                await ws.send(f"error: {_scrub(str(e))}")
                continue
            except Exception as e:
                self.stats["internal_errors"] += 1
                log.exception("policy failed on a request from %s", ws.remote_address)
                await ws.send(
                    f"error: internal error in the policy ({type(e).__name__}: {_scrub(str(e))}); "
                    "see the server log"
                )
                await ws.close(code=1011, reason="internal error")
                return
            await ws.send(payload)
            errors = 0
            prev_total_ms = (time.perf_counter() - start) * 1000.0

    def _parse(self, frame: Any) -> dict:
        if isinstance(frame, str):
            raise DecodeError("expected a binary msgpack-numpy frame, received a text frame")
        return validate_observation(unpackb(frame, limits=self.config.decode_limits), self._spec)

    @staticmethod
    def _run(session: PolicySession, obs: dict) -> tuple[dict, float]:
        t0 = time.perf_counter()
        if obs.pop("control/reset", False):
            session.reset()
        if obs.pop("control/observe_only", False):
            session.observe(obs)
            out = {"observed": True}
        else:
            out = dict(session.infer(obs))
        return out, (time.perf_counter() - t0) * 1000.0

    # ------------------------------------------------------------------ lifecycle
    async def serve(self, *, handle_signals: bool = True) -> None:
        """Run until `stop()` (or SIGTERM/SIGINT when `handle_signals`)."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if handle_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._loop.add_signal_handler(sig, self._stop.set)
        async with serve(
            self._handler,
            self.config.host,
            self.config.port,
            process_request=self._process_request,
            max_size=self.config.max_message_bytes,
            compression=None,
            open_timeout=self.config.handshake_timeout_s,
            ping_interval=self.config.ping_interval_s,
            ping_timeout=self.config.ping_timeout_s,
        ) as server:
            self.port = server.sockets[0].getsockname()[1]
            log.info("serving on ws://%s:%d", self.config.host, self.port)
            self.ready.set()
            await self._stop.wait()
            log.info("shutting down: closing %d connection(s)", self._active)
            server.close(close_connections=True)
            await server.wait_closed()
        self._executor.shutdown(wait=True, cancel_futures=True)
        self._decoder.shutdown(wait=True, cancel_futures=True)
        log.info("server stopped (%s)", ", ".join(f"{k} {v}" for k, v in self.stats.items()))

    def stop(self) -> None:
        """Thread-safe graceful stop."""
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)


class ServerThread:
    """Run a `PolicyServer` on a background thread (tests, `bench serve`)."""

    def __init__(self, server: PolicyServer):
        self.server = server
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="policy-server", daemon=True)

    def _main(self) -> None:
        try:
            asyncio.run(self.server.serve(handle_signals=False))
        except BaseException as e:  # noqa: BLE001 - surfaced by start()
            self._error = e
            self.server.ready.set()

    def start(self, timeout: float = 30.0) -> ServerThread:
        self._thread.start()
        if not self.server.ready.wait(timeout) or self._error is not None:
            raise RuntimeError(f"policy server did not start: {self._error!r}")
        return self

    @property
    def url(self) -> str:
        return f"ws://{self.server.config.host}:{self.server.port}"

    def stop(self, timeout: float = 30.0) -> None:
        self.server.stop()
        self._thread.join(timeout)

    def __enter__(self) -> ServerThread:  # noqa: PYI034
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
