import json

import pytest
import torch
from safetensors.torch import load_file

import futureduet as fd
from futureduet.configs.presets import miniature
from futureduet.models.checkpoint import CheckpointError
from futureduet.models.futureduet import FutureDuet

STATS = {"action": {"mode": ["zscore"] * 4, "mean": [0.0] * 4, "std": [1.0] * 4, "min": [-1.0] * 4, "max": [1.0] * 4}}


@pytest.mark.parametrize("cfg", [fd.get_config("tiny"), miniature(fd.get_config("paper-libero"))], ids=["tiny", "libero"])
def test_round_trip_is_bit_identical(tmp_path, cfg):
    torch.manual_seed(0)
    model = cfg.create_model()
    model.norm_stats = STATS
    model.save_pretrained(tmp_path / "ckpt")
    again = FutureDuet.from_pretrained(tmp_path / "ckpt")
    a, b = model.state_dict(), again.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert again.norm_stats == STATS and again.cfg == cfg
    obs, noise = cfg.fake_observation(1), torch.randn(1, cfg.horizon, cfg.action_dim)
    assert torch.equal(model.eval().sample_actions(obs, noise=noise), again.eval().sample_actions(obs, noise=noise))


def test_deployed_checkpoint_loads_deployed(tmp_path):
    cfg = fd.get_config("tiny")
    d = cfg.create_model().deploy().save_pretrained(tmp_path / "dep")
    assert not [k for k in load_file(str(d / "model.safetensors")) if k.startswith("dpt_decoder.")]
    m = FutureDuet.from_pretrained(d)
    assert m.deployed and m.dpt_decoder is None


def test_corrupt_checkpoints_fail_clearly(tmp_path):
    cfg = fd.get_config("tiny")
    d = cfg.create_model().save_pretrained(tmp_path / "c")
    (d / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="config.json is not valid JSON"):
        FutureDuet.from_pretrained(d)
    d = cfg.create_model().save_pretrained(tmp_path / "c")
    w = d / "model.safetensors"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="model.safetensors does not match its sha256"):
        FutureDuet.from_pretrained(d)
    with pytest.raises(CheckpointError, match="model.safetensors could not be read"):
        FutureDuet.from_pretrained(d, verify=False)
    d = cfg.create_model().save_pretrained(tmp_path / "c")
    conf = json.loads((d / "config.json").read_text())
    conf["action_dim"] = 7
    (d / "config.json").write_text(json.dumps(conf))
    with pytest.raises(CheckpointError, match="action_dit.action_in.weight"):
        FutureDuet.from_pretrained(d)
    with pytest.raises(CheckpointError, match="not found"):
        FutureDuet.from_pretrained(tmp_path / "nope")


def test_save_replaces_atomically(tmp_path):
    cfg = fd.get_config("tiny")
    torch.manual_seed(1)
    m1 = cfg.create_model()
    m1.save_pretrained(tmp_path / "x")
    torch.manual_seed(2)
    m2 = cfg.create_model()
    m2.save_pretrained(tmp_path / "x")
    loaded = FutureDuet.from_pretrained(tmp_path / "x")
    k = "action_dit.action_in.weight"
    assert torch.equal(loaded.state_dict()[k], m2.state_dict()[k])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x"]


def test_one_flipped_weight_byte_is_refused_unless_no_verify(tmp_path):
    cfg = fd.get_config("tiny")
    d = cfg.create_model().save_pretrained(tmp_path / "c")
    meta = json.loads((d / "meta.json").read_text())
    assert set(meta["sha256"]) == {"model.safetensors"} and len(meta["sha256"]["model.safetensors"]) == 64
    w = d / "model.safetensors"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0x01  # inside a tensor's bytes: safetensors' header check cannot see it
    w.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="does not match its sha256"):
        FutureDuet.from_pretrained(d)
    FutureDuet.from_pretrained(d, verify=False)  # the documented escape for huge files


def test_checkpoint_without_manifest_still_loads(tmp_path):
    d = fd.get_config("tiny").create_model().save_pretrained(tmp_path / "c")
    meta = json.loads((d / "meta.json").read_text())
    del meta["sha256"]
    (d / "meta.json").write_text(json.dumps(meta))
    assert FutureDuet.from_pretrained(d).cfg.name == "tiny"


@pytest.mark.parametrize("std, why", [(-1.0, "must be >= 0"), (1e308, "beyond float32 range")])
def test_norm_stats_with_unusable_std_are_refused(tmp_path, std, why):
    model = fd.get_config("tiny").create_model()
    model.norm_stats = {"action": {**STATS["action"], "std": [1.0, std, 1.0, 1.0]}}
    d = model.save_pretrained(tmp_path / "c")
    with pytest.raises(CheckpointError, match=f"norm_stats.json.*{why}"):
        FutureDuet.from_pretrained(d)
