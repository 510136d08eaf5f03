import dataclasses
import json

import pytest

import futureduet as fd
from futureduet.configs import ConfigError, FutureDuetConfig
from futureduet.configs.presets import miniature, variant

REQUIRED = {"tiny", "paper-robotwin", "paper-libero", "fastwam-robotwin", "fastwam-libero", "fastwam-tiny"}


def test_registry_has_required_presets():
    assert REQUIRED <= set(fd.list_configs())


def test_typo_suggests_close_names():
    with pytest.raises(ConfigError, match="Did you mean 'paper-robotwin'"):
        fd.get_config("paper-robotwn")


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_json_round_trip(name):
    cfg = fd.get_config(name)
    again = FutureDuetConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg


def test_unknown_field_is_named():
    d = fd.get_config("tiny").to_dict()
    d["wrist"]["pathwya"] = "separate"
    with pytest.raises(ConfigError, match="pathwya"):
        FutureDuetConfig.from_dict(d)


def test_bad_literal_is_named():
    d = fd.get_config("tiny").to_dict()
    d["wrist"]["target"] = "pixels"
    with pytest.raises(ConfigError, match="wrist.target"):
        FutureDuetConfig.from_dict(d)


def test_paper_robotwin_dimensions():
    c = fd.get_config("paper-robotwin")
    v = c.video
    assert (v.in_channels, v.patch_size, v.inner_dim, v.ffn_dim, v.num_attention_heads, v.attention_head_dim) == (
        48, (1, 2, 2), 3072, 14336, 24, 128,
    )
    assert (v.num_layers, v.text_dim) == (30, 4096)
    assert c.action.hidden_dim == 1024 and c.action.num_attention_heads * c.action.attention_head_dim == 3072
    assert (c.action_dim, c.state_dim, c.num_raw_frames, c.horizon, c.video_stride) == (14, 14, 33, 32, 4)
    assert c.num_video_frames == 9 and c.num_latent_frames == 3 and c.num_inference_steps == 10
    assert c.wrist.num_views == 2
    lib = fd.get_config("paper-libero")
    assert (lib.action_dim, lib.state_dim, lib.wrist.num_views, lib.main_image_size) == (7, 8, 1, (224, 224))


def test_fastwam_is_the_unified_baseline():
    for name in ("fastwam-robotwin", "fastwam-libero", "fastwam-tiny"):
        c = fd.get_config(name)
        assert c.wrist.pathway == "unified" and c.main_targets == ("rgb",) and not c.has_wrist_predictor
    assert fd.get_config("fastwam-robotwin").video_image_size == (384, 320)
    assert fd.get_config("fastwam-libero").video_image_size == (224, 448)


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"pathway": "unified", "wrist_target": "latent"}, "needs wrist.pathway='separate'"),
        ({"pathway": "none", "wrist_target": "rgb"}, "no wrist views"),
        ({"main_targets": ("rgb", "depth")}, "unknown entries"),
        ({"pathway": "unified", "wrist_target": "rgb", "wrist_encoder": "teacher"}, "deployed heavy encoder"),
    ],
)
def test_invalid_switch_combinations(changes, match):
    with pytest.raises(ConfigError, match=match):
        variant(fd.get_config("tiny"), **changes)


def test_attention_width_mismatch_is_explained():
    c = fd.get_config("tiny")
    bad = dataclasses.replace(c, action=dataclasses.replace(c.action, num_attention_heads=2))
    with pytest.raises(ConfigError, match="share one attention"):
        bad.validate()


def test_every_switch_applies_to_every_preset():
    for name in ("tiny", "paper-robotwin", "paper-libero"):
        base = fd.get_config(name)
        for pathway, target in (("none", "none"), ("unified", "rgb"), ("unified", "none"), ("separate", "none"),
                                ("separate", "rgb"), ("separate", "latent")):
            for targets in (("rgb",), ("rgb", "mask"), ("rgb", "skeleton"), ("rgb", "mask", "skeleton")):
                variant(base, pathway=pathway, wrist_target=target, main_targets=targets)
        variant(base, wrist_encoder="teacher", wrist_target="none")
        assert miniature(base).wrist.num_views == base.wrist.num_views


def test_command_line_overrides_with_tyro():
    from futureduet.configs.overrides import apply_overrides

    cfg = apply_overrides(fd.get_config("tiny"), ["--model.wrist.pathway", "unified", "--model.wrist.target", "rgb",
                                                  "--model.main-targets", "rgb", "mask", "--model.loss.lambda-mask", "0.5"])
    assert (cfg.wrist.pathway, cfg.main_targets, cfg.loss.lambda_mask) == ("unified", ("rgb", "mask"), 0.5)
    with pytest.raises(ConfigError, match="needs wrist.pathway='separate'"):
        apply_overrides(fd.get_config("tiny"), ["--model.wrist.pathway", "unified"])  # target stays latent
    with pytest.raises(SystemExit):
        apply_overrides(fd.get_config("tiny"), ["--model.wrist.pathway", "sideways"])
