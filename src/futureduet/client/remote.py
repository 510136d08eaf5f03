"""`RemotePolicy`: the `Policy` interface (reset / observe / infer / metadata) over the websocket
protocol of `futureduet serve`. Torch-free, so simulator venvs (LIBERO, RoboTwin) can use it.

It speaks the same frames as openpi-client's `WebsocketClientPolicy` (msgpack-numpy, metadata on
connect, text frames for errors) and adds FutureDuet's optional control keys: `reset()` marks the
next observation with `control/reset`, and `observe(obs)` sends `control/observe_only` so frames
executed between re-plans still reach the episode history on the server.
"""

from __future__ import annotations

import time

from websockets.sync.client import ClientConnection, connect

from futureduet.client.codec import packb, unpackb


class RemotePolicyError(RuntimeError):
    """The server answered with an error frame (its text is the message)."""


class RemotePolicy:
    def __init__(
        self,
        url: str = "ws://127.0.0.1:8000",
        api_key: str | None = None,
        *,
        connect_timeout: float = 60.0,
        max_message_bytes: int | None = 64 * 2**20,
    ):
        self.url = url if url.startswith("ws") else f"ws://{url}"
        self._api_key = api_key
        self._max = max_message_bytes
        self._ws, self.metadata = self._connect(connect_timeout)
        self._pending_reset = False
        self.last_server_timing: dict[str, float] = {}

    def _connect(self, timeout: float) -> tuple[ClientConnection, dict]:
        headers = {"Authorization": f"Api-Key {self._api_key}"} if self._api_key else None
        deadline = time.monotonic() + timeout
        while True:
            try:
                ws = connect(
                    self.url,
                    compression=None,
                    max_size=self._max,
                    additional_headers=headers,
                    open_timeout=10,
                )
                break
            except ConnectionRefusedError:  # server still loading the checkpoint
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        first = ws.recv()
        if isinstance(first, str):
            ws.close()
            raise RemotePolicyError(f"server at {self.url} sent an error instead of metadata: {first}")
        return ws, unpackb(first)

    # ------------------------------------------------------------------ Policy interface
    def reset(self) -> None:
        self._pending_reset = True

    def observe(self, obs: dict) -> None:
        self._request({**obs, "control/observe_only": True})

    def infer(self, obs: dict) -> dict:
        return self._request(dict(obs))

    def _request(self, obs: dict) -> dict:
        if self._pending_reset:
            obs["control/reset"] = True
        self._ws.send(packb(obs))
        reply = self._ws.recv()
        if isinstance(reply, str):
            raise RemotePolicyError(reply)
        self._pending_reset = False
        out = unpackb(reply)
        self.last_server_timing = dict(out.pop("server_timing", {}) or {})
        return out

    def close(self) -> None:
        self._ws.close()

    def __enter__(self) -> RemotePolicy:  # noqa: PYI034
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def healthz(url: str, timeout: float = 10.0) -> int:
    """HTTP status of the server's `/healthz` (200 when it is up); `url` is its ws:// address."""
    import urllib.error
    import urllib.request

    http_url = url.replace("wss://", "https://").replace("ws://", "http://").rstrip("/") + "/healthz"
    try:
        with urllib.request.urlopen(http_url, timeout=timeout) as r:
            return int(r.status)
    except urllib.error.HTTPError as e:
        return int(e.code)
