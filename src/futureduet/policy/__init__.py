"""Deployment-side policy: `Policy` (checkpoint -> actions, episode history, normalisation), the
input spec a checkpoint publishes (`spec`) and the observation validation against it
(`validation`). The torch-free client side (codec, `RemotePolicy`, `ActionChunkBroker`, image
fitting) is `futureduet.client`.

`Policy` is imported lazily: `futureduet.policy.spec` and `futureduet.policy.validation` need no torch.
"""

from __future__ import annotations

__all__ = ["Policy"]


def __getattr__(name):
    if name == "Policy":
        from futureduet.policy.policy import Policy

        return Policy
    raise AttributeError(f"module 'futureduet.policy' has no attribute {name!r}")
