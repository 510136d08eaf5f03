"""Policy-level observation keys and the input spec a checkpoint publishes.

Camera roles come from the config: `main_camera_key` is the dataset key of the main view,
`wrist_camera_keys` (first `wrist.num_views` of them) those of the wrist views. They map to the
openpi-style policy keys of docs/interfaces.md:

| views | dataset keys (config)                   | policy keys                                        |
|-------|-----------------------------------------|----------------------------------------------------|
| main  | `main_camera_key`                       | `observation/image`                                |
| 1     | `wrist_camera_keys[0]`                  | `observation/wrist_image`                          |
| 2     | `wrist_camera_keys[0]`, `[1]`           | `observation/wrist_image_left`, `..._right`        |
| V > 2 | `wrist_camera_keys[i]`                  | `observation/wrist_image_<i>`                      |

The input spec (`metadata["input_spec"]`) lists every key with its shape and dtype; by default
images must arrive at the config's sizes (clients resize: the LIBERO client reads the spec).
With `any_image_size=True` image height/width are `None` (any size; the policy resizes with the
shared preprocessing rule). The prompt entry carries `max_chars` (default `MAX_PROMPT_CHARS`):
longer prompts are refused at validation, since encoding cost grows with length and every distinct
prompt stays in the prompt cache.
"""

from __future__ import annotations

from typing import Any

from futureduet.configs import FutureDuetConfig

MAIN_IMAGE_KEY = "observation/image"
STATE_KEY = "observation/state"
PROMPT_KEY = "prompt"
# Far above any task instruction (LIBERO's and RoboTwin's are < 300 characters) and above what the
# text encoders read anyway (they truncate to `text_len` tokens).
MAX_PROMPT_CHARS = 2000


def wrist_policy_keys(num_views: int) -> list[str]:
    if num_views <= 0:
        return []
    if num_views == 1:
        return ["observation/wrist_image"]
    if num_views == 2:
        return ["observation/wrist_image_left", "observation/wrist_image_right"]
    return [f"observation/wrist_image_{i}" for i in range(num_views)]


def num_wrist_inputs(cfg: FutureDuetConfig) -> int:
    """Wrist views the policy receives (also for the unified pathway, which tiles them)."""
    return cfg.wrist.num_views if cfg.uses_wrist_views else 0


def camera_key_map(cfg: FutureDuetConfig) -> dict[str, str]:
    """dataset key -> policy key, e.g. {"observation.images.main": "observation/image", ...}."""
    n = num_wrist_inputs(cfg)
    out = {cfg.main_camera_key: MAIN_IMAGE_KEY}
    out.update(zip(cfg.wrist_camera_keys[:n], wrist_policy_keys(n)))
    return out


def build_input_spec(
    cfg: FutureDuetConfig, *, any_image_size: bool = False, max_prompt_chars: int = MAX_PROMPT_CHARS
) -> dict[str, dict[str, Any]]:
    def image(size) -> dict[str, Any]:
        h, w = (None, None) if any_image_size else (int(size[0]), int(size[1]))
        return {"shape": [h, w, 3], "dtype": "uint8"}

    spec: dict[str, dict[str, Any]] = {MAIN_IMAGE_KEY: image(cfg.main_image_size)}
    for key in wrist_policy_keys(num_wrist_inputs(cfg)):
        spec[key] = image(cfg.wrist.image_size)
    spec[STATE_KEY] = {"shape": [int(cfg.state_dim)], "dtype": "float32"}
    spec[PROMPT_KEY] = {"shape": [], "dtype": "str", "max_chars": int(max_prompt_chars)}
    return spec


def fake_policy_observation(cfg: FutureDuetConfig, seed: int = 0, prompt: str = "pick up the block") -> dict:
    """A valid policy-level observation for `cfg` (random images and state), for tests and benches."""
    import numpy as np

    rng = np.random.default_rng(seed)
    obs: dict[str, Any] = {}
    for key, entry in build_input_spec(cfg).items():
        if entry["dtype"] == "uint8":
            obs[key] = rng.integers(0, 256, size=entry["shape"], dtype=np.uint8)
        elif entry["dtype"] == "float32":
            obs[key] = rng.standard_normal(entry["shape"]).astype(np.float32)
    obs[PROMPT_KEY] = prompt
    return obs
