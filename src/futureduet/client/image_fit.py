"""Torch-free image helpers for simulator clients (LIBERO and RoboTwin venvs have no torch).

Clients send uint8 (H, W, 3) images. When the server's input spec fixes an image size, the client
resizes with PIL's antialiased bilinear filter, the CPU reference that torch's
`interpolate(mode="bilinear", antialias=True)` (the training rule, `policy/preprocessing.py`)
was built to match; values agree to within rounding. For bit-exact training preprocessing, start
the server with `--any-image-size` and send the native images: the server then resizes them with
the training code itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def fit_image(image: np.ndarray, spec_shape: Sequence[Any]) -> np.ndarray:
    """uint8 (H, W, 3) -> the spec's (h, w, 3); unchanged when the spec leaves the size open."""
    image = np.ascontiguousarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"expected a uint8 (H, W, 3) image, got {image.dtype} {image.shape}")
    h, w = spec_shape[0], spec_shape[1]
    if h is None or w is None or (int(h), int(w)) == image.shape[:2]:
        return image
    from PIL import Image

    return np.asarray(Image.fromarray(image).resize((int(w), int(h)), Image.BILINEAR), dtype=np.uint8)


def fit_observation(obs: dict, input_spec: dict) -> dict:
    """Resize every uint8 image of `obs` to its input-spec shape; cast float arrays to float32."""
    out = dict(obs)
    for key, entry in input_spec.items():
        if key not in out:
            continue
        if entry.get("dtype") == "uint8":
            out[key] = fit_image(out[key], entry["shape"])
        elif entry.get("dtype") == "float32":
            out[key] = np.asarray(out[key], dtype=np.float32)
    return out
