"""Full-size presets build on the meta device (no memory) with the paper's parameter counts."""

import pytest
import torch

import futureduet as fd


@pytest.mark.parametrize("name", ["paper-robotwin", "paper-libero", "fastwam-robotwin"])
def test_meta_build_and_parameter_counts(name):
    with torch.device("meta"):
        model = fd.get_config(name).create_model()
    counts = model.parameter_counts()
    assert all(p.device.type == "meta" for p in model.parameters())
    assert 4.9e9 < counts["video_dit"] < 5.1e9  # Wan2.2-TI2V-5B
    assert 0.9e9 < counts["action_dit"] < 1.15e9
    print(name, {k: f"{v / 1e6:.1f}M" for k, v in counts.items()})
    if name.startswith("paper"):
        # "lightweight": 7.8 M, 0.16% of the VideoDiT (docs/architecture.md quotes this number)
        assert 0.0015 < counts["wrist_encoder"] / counts["video_dit"] < 0.0017
