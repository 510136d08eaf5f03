"""Torch-free client side of a FutureDuet policy: what a simulator venv, a robot loop or another
process needs to drive a checkpoint, and nothing of the model stack.

- `codec`: msgpack-numpy frames (openpi-client's wire format), also used by `futureduet serve`;
- `RemotePolicy` (`remote`): the `Policy` interface (reset / observe / infer / metadata) over the
  websocket protocol of `futureduet serve`;
- `ActionChunkBroker` (`broker`): the one chunk executor (one action per control step, a new chunk
  every `replan_steps`, executed frames observed), and `replan_steps_from(metadata)`, the default
  every client uses: the checkpoint's published `replan_steps`;
- `fit_observation` / `fit_image` (`image_fit`): images resized to the server's input spec.

Importing this package (or any module in it) never imports torch: tests/client checks it in a
fresh interpreter. It needs numpy, msgpack, websockets and (to resize) Pillow. The LIBERO client
(`futureduet.eval.libero`), the RoboTwin adapter (`futureduet.eval.robotwin`) and `eval sim` use it.
"""

from __future__ import annotations

from futureduet.client.broker import ActionChunkBroker, ChunkPolicy, replan_steps_from
from futureduet.client.codec import DecodeError, EncodeError, packb, unpackb
from futureduet.client.image_fit import fit_image, fit_observation
from futureduet.client.remote import RemotePolicy, RemotePolicyError, healthz

__all__ = [
    "ActionChunkBroker",
    "ChunkPolicy",
    "DecodeError",
    "EncodeError",
    "RemotePolicy",
    "RemotePolicyError",
    "fit_image",
    "fit_observation",
    "healthz",
    "packb",
    "replan_steps_from",
    "unpackb",
]
