"""Chunk broker, image preprocessing and the camera-key / input-spec mapping."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from futureduet.client.broker import ActionChunkBroker
from futureduet.configs import get_config
from futureduet.policy.preprocessing import preprocess_images, to_uint8
from futureduet.policy.spec import build_input_spec, camera_key_map


class CountingPolicy:
    def __init__(self, horizon=6, dim=2):
        self.horizon, self.dim = horizon, dim
        self.infers, self.observes, self.resets = 0, 0, 0

    def infer(self, obs):
        self.infers += 1
        base = 100 * self.infers
        return {
            "actions": (base + np.arange(self.horizon * self.dim))
            .reshape(self.horizon, self.dim)
            .astype(np.float32)
        }

    def observe(self, obs):
        self.observes += 1

    def reset(self):
        self.resets += 1


def test_broker_replans_every_interval_and_observes_between():
    p = CountingPolicy()
    broker = ActionChunkBroker(p, replan_steps=4)
    broker.reset()
    got = [broker.step({})[0] for _ in range(9)]
    assert p.infers == 3 and p.observes == 6 and p.resets == 1
    assert got[:4] == [100, 102, 104, 106] and got[4:8] == [200, 202, 204, 206] and got[8] == 300
    assert broker.remaining().shape == (3, 2)


def test_broker_interval_longer_than_chunk_uses_whole_chunk():
    p = CountingPolicy(horizon=3)
    broker = ActionChunkBroker(p, replan_steps=10, observe_between=False)
    for _ in range(6):
        broker.step({})
    assert p.infers == 2 and p.observes == 0
    with pytest.raises(ValueError):
        ActionChunkBroker(p, replan_steps=0)


def test_broker_temporal_ensemble_averages_every_chunk_covering_the_step():
    # chunk k (k-th query) holds 100k + 2i at step i of the chunk; re-plan every 2, chunks of 6
    p = CountingPolicy()
    broker = ActionChunkBroker(p, replan_steps=2, temporal_ensemble=0.0)  # equal weights
    broker.reset()
    got = [broker.step({})[0] for _ in range(5)]
    assert got == [100, 102, (104 + 200) / 2, (106 + 202) / 2, (108 + 204 + 300) / 3]
    assert p.infers == 3 and p.observes == 2
    weighted = ActionChunkBroker(CountingPolicy(), replan_steps=2, temporal_ensemble=float(np.log(2)))
    last = [weighted.step({})[0] for _ in range(5)][-1]  # weights 1, 1/2, 1/4, oldest plan first
    np.testing.assert_allclose(last, (108 + 204 / 2 + 300 / 4) / 1.75, rtol=1e-6)
    broker.reset()  # a new episode forgets the old plans
    assert broker.step({})[0] == 400 and len(broker._plans) == 1
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="temporal_ensemble"):
            ActionChunkBroker(p, replan_steps=2, temporal_ensemble=bad)


def test_preprocessing_range_layout_and_resize():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (48, 80, 3), dtype=np.uint8)
    same = preprocess_images(img, (48, 80))
    assert same.shape == (3, 48, 80) and same.dtype == torch.float32
    torch.testing.assert_close(same, torch.from_numpy(img).permute(2, 0, 1).float() / 127.5 - 1)
    np.testing.assert_array_equal(to_uint8(same), img)
    small = preprocess_images(img, (24, 40))
    ref = F.interpolate(same[None], size=(24, 40), mode="bilinear", antialias=True, align_corners=False)[0]
    torch.testing.assert_close(small, ref.clamp(-1, 1))
    # the very function the training data pipeline uses
    from futureduet.data.transforms import to_model_images

    torch.testing.assert_close(small, to_model_images(img[None], (24, 40))[0], rtol=0, atol=0)
    assert small.min() >= -1 and small.max() <= 1
    batch = preprocess_images(np.stack([img, img]), (24, 40))
    assert batch.shape == (2, 3, 24, 40)
    with pytest.raises(TypeError):
        preprocess_images(img.astype(np.float32), (24, 40))


def test_camera_roles_map_to_policy_keys():
    single = get_config("tiny")
    assert camera_key_map(single) == {
        single.main_camera_key: "observation/image",
        single.wrist_camera_keys[0]: "observation/wrist_image",
    }
    bi = get_config("tiny-bimanual")
    spec = build_input_spec(bi)
    assert list(spec) == [
        "observation/image",
        "observation/wrist_image_left",
        "observation/wrist_image_right",
        "observation/state",
        "prompt",
    ]
    assert spec["observation/state"]["shape"] == [14]
    assert build_input_spec(bi, any_image_size=True)["observation/image"]["shape"] == [None, None, 3]
    libero = get_config("paper-libero")
    assert camera_key_map(libero)["observation.images.wrist_image"] == "observation/wrist_image"
