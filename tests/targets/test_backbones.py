"""Real transformers/diffusers classes on the cache's code paths, with tiny random configs saved to
and loaded from a temporary directory (no weights are downloaded): SAM 3, V-JEPA 2, Wan VAE, umT5;
plus the shipped all-MiniLM-L6-v2 text encoder and the JEPA teacher pretraining."""

import dataclasses
import json

import numpy as np
import pytest
import torch

import futureduet
from futureduet.configs import CodecConfig
from futureduet.data.errors import DataError
from futureduet.targets.build import build_cache
from futureduet.targets.text import TextEncoder, minilm_path


def _minilm_tokenizer(path):
    from transformers import AutoTokenizer

    AutoTokenizer.from_pretrained(str(minilm_path())).save_pretrained(str(path))


def test_minilm_is_a_pretrained_encoder():
    enc = TextEncoder.from_config(futureduet.get_config("tiny"))
    e, m = enc.encode(["open the drawer", "pull the drawer open", "push the puck to the goal"])
    assert e.shape == (3, 16, 384) and m.dtype == torch.bool
    assert (e[~m] == 0).all()
    pooled = torch.stack([e[i][m[i]].mean(0) for i in range(3)])
    sim = torch.nn.functional.cosine_similarity(pooled[:, None], pooled[None], dim=-1)
    assert sim[0, 1] > sim[0, 2] + 0.05  # paraphrases closer than an unrelated task: not a random net


def test_umt5_path(tmp_path):
    from transformers import UMT5Config, UMT5EncoderModel

    d = tmp_path / "wan"
    UMT5EncoderModel(UMT5Config(vocab_size=30522, d_model=32, d_kv=8, d_ff=64, num_layers=1, num_heads=4)).save_pretrained(
        str(d / "text_encoder"))
    _minilm_tokenizer(d / "tokenizer")
    enc = TextEncoder("umt5", d, text_len=24, text_dim=32)
    e, m = enc.encode(["stack the blocks", "x"])
    assert e.shape == (2, 24, 32) and m.sum(1).tolist()[0] > m.sum(1).tolist()[1]
    assert (e[~m] == 0).all() and enc.model_id.startswith("umt5:")
    with pytest.raises(ValueError, match="text_dim is 64"):
        TextEncoder("umt5", d, text_len=24, text_dim=64)


def test_sam3_masks_from_text_prompts(tmp_path):
    from transformers import CLIPTextConfig, Sam3Config, Sam3Model
    from transformers.models.sam3.configuration_sam3 import (
        Sam3DETRDecoderConfig,
        Sam3DETREncoderConfig,
        Sam3GeometryEncoderConfig,
        Sam3MaskDecoderConfig,
        Sam3VisionConfig,
        Sam3ViTConfig,
    )

    from futureduet.targets.masks import Sam3Masker

    small = {"hidden_size": 32, "num_attention_heads": 2, "intermediate_size": 64}
    vit = Sam3ViTConfig(num_hidden_layers=2, image_size=56, patch_size=14, window_size=2, global_attn_indexes=[1],
                        pretrain_image_size=56, **small)
    cfg = Sam3Config(
        vision_config=Sam3VisionConfig(backbone_config=vit, fpn_hidden_size=32, backbone_feature_sizes=[[16, 16], [8, 8], [4, 4]]),
        text_config=CLIPTextConfig(vocab_size=30522, projection_dim=32, num_hidden_layers=1, max_position_embeddings=16, **small),
        geometry_encoder_config=Sam3GeometryEncoderConfig(num_layers=1, **small),
        detr_encoder_config=Sam3DETREncoderConfig(num_layers=1, **small),
        detr_decoder_config=Sam3DETRDecoderConfig(num_layers=1, num_queries=4, **small),
        mask_decoder_config=Sam3MaskDecoderConfig(hidden_size=32, num_attention_heads=2),
    )
    d = tmp_path / "sam3"
    torch.manual_seed(0)
    Sam3Model(cfg).save_pretrained(str(d))
    _minilm_tokenizer(d)
    masker = Sam3Masker(d, {"open the drawer": ["drawer handle", None]}, threshold=0.0)
    frames = np.random.default_rng(0).integers(0, 255, (3, 40, 40, 3), dtype=np.uint8)
    m, v = masker(frames, "open the drawer", channels=2, map_hw=(32, 32))
    assert m.shape == (3, 2, 32, 32) and m.dtype == torch.uint8 and set(m.unique().tolist()) <= {0, 1}
    assert v[:, 0].all() and not v[:, 1].any()  # no target phrase: channel 1 invalid, never guessed
    with pytest.raises(DataError, match="not in the SAM 3 vocabulary"):
        masker(frames, "an unknown task", channels=2, map_hw=(32, 32))


def _cfg_with(cfg, **wrist_teacher):
    t = dataclasses.replace(cfg.wrist.teacher, **wrist_teacher)
    return dataclasses.replace(cfg, wrist=dataclasses.replace(cfg.wrist, teacher=t)).validate()


def test_vjepa2_teacher_saved_loaded_and_recorded(tiny_dataset, tmp_path):
    from transformers import VJEPA2Model

    from futureduet.models.teacher import tiny_vjepa2_config

    cfg = futureduet.get_config("tiny").replace(main_targets=("rgb",))
    torch.manual_seed(1)
    VJEPA2Model(tiny_vjepa2_config(cfg.wrist.teacher)).save_pretrained(str(tmp_path / "vjepa"))
    c2 = _cfg_with(cfg, pretrained_path=str(tmp_path / "vjepa"))
    build_cache(c2, tiny_dataset, tmp_path / "c", episodes_per_shard=3, rank=0, world=1)
    man = json.loads((tmp_path / "c" / "shards" / "shard-00000.json").read_text())
    assert man["producers"]["teacher"].startswith("tiny_vjepa2:") and "random" not in man["producers"]["teacher"]
    assert man["tensors"]["wrist_latents"]["shape"] == [42, 1, cfg.wrist.teacher.tokens_per_view, 64]


def test_teacher_pretrain_learns_and_loads(tiny_dataset, tmp_path, capsys):
    from futureduet.models.teacher import build_teacher
    from futureduet.targets import teacher_cli

    assert teacher_cli.main(["pretrain", "--config", "tiny", "--data", str(tiny_dataset), "--out", str(tmp_path / "t"),
                             "--steps", "8", "--batch-size", "2", "--lr", "2e-3"]) == 0
    out = capsys.readouterr()
    assert "8/8" in out.err and "step     7  loss" in out.out  # the bar, and the log lines beside it
    info = json.loads((tmp_path / "t" / "futureduet_teacher.json").read_text())
    assert info["train_loss_last"] < info["train_loss_first"]
    assert info["data"][0]["episodes"] == 3
    cfg = _cfg_with(futureduet.get_config("tiny"), pretrained_path=str(tmp_path / "t"))
    z = build_teacher(cfg.wrist.teacher).encode_clip(torch.rand(2, 8, 3, 64, 64) * 2 - 1)
    assert z.shape == (2, cfg.wrist.teacher.tokens_per_view, 64) and torch.isfinite(z).all()


def test_wan_vae_codec_path(tmp_path):
    import fake_lerobot as fl
    from diffusers import AutoencoderKLWan

    d = tmp_path / "vae"
    torch.manual_seed(0)
    AutoencoderKLWan(base_dim=16, z_dim=16, dim_mult=[1, 2, 2, 2], num_res_blocks=1,
                     temperal_downsample=[False, True, True]).save_pretrained(str(d))
    base = futureduet.get_config("tiny").replace(main_targets=("rgb",))
    video = dataclasses.replace(base.video, in_channels=16, out_channels=16)
    wrist = dataclasses.replace(base.wrist, pathway="none", target="none", num_views=0)
    cfg = base.replace(video=video, wrist=wrist, codec=CodecConfig(
        kind="wan_vae", latent_channels=16, spatial_factor=8, temporal_factor=4, pretrained_path=str(d),
        vae_patch_size=None, vae_is_residual=False)).validate()
    fl.write_dataset(tmp_path / "ds", lengths=(3,))
    build_cache(cfg, tmp_path / "ds", tmp_path / "c", rank=0, world=1, batch_size=3)
    man = json.loads((tmp_path / "c" / "shards" / "shard-00000.json").read_text())
    assert man["tensors"]["video_latents"]["shape"] == [3, 16, 3, 8, 8]
    assert man["producers"]["codec"].startswith("wan_vae:") and "random" not in man["producers"]["codec"]
