"""Sampled delta_k read their masks and skeletons from the per-frame cache; one cache serves both
the sampled (default) and the fixed setting, so switching needs no rebuild."""

import dataclasses

import numpy as np
import torch

import futureduet
from futureduet.samples import WindowDataset
from futureduet.targets.build import config_fingerprint, verify_cache
from futureduet.targets.cache_reader import CacheReader


def _with(cfg, sampling):
    return cfg.replace(aux=dataclasses.replace(cfg.aux, offset_sampling=sampling)).validate()


def test_one_cache_serves_both_settings(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    fixed = _with(cfg, "fixed")
    assert config_fingerprint(fixed) == config_fingerprint(cfg)
    assert verify_cache(tiny_cache, fixed, tiny_dataset, checksum=False) == []
    ds = WindowDataset(fixed, tiny_dataset, tiny_cache)
    s = ds[0]
    assert "aux_offsets" not in s
    reader = CacheReader(tiny_cache)
    reader.fix_offsets({e.index: e.length for e in ds.ds.episodes})
    torch.testing.assert_close(s["aux_masks"], reader.rows("masks", 0, list(cfg.future_offsets)).float())


def test_sampled_targets_are_the_cached_frames_at_t_plus_delta(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    ds = WindowDataset(cfg, tiny_dataset, tiny_cache, seed=3)
    reader = CacheReader(tiny_cache)
    reader.fix_offsets({e.index: e.length for e in ds.ds.episodes})
    choices = cfg.future_offset_choices
    drawn = [set() for _ in choices]
    for i in range(len(ds)):
        s = ds[i]
        ep, t = (int(v) for v in ds.samples[i])
        L = ds.ds.episode(ep).length
        off = s["aux_offsets"]
        assert off.dtype == torch.int64
        for k, d in enumerate(off.tolist()):
            assert d in choices[k]
            drawn[k].add(d)
        frames = np.minimum(t + off.numpy(), L - 1)
        torch.testing.assert_close(s["aux_masks"], reader.rows("masks", ep, frames).float())
        torch.testing.assert_close(s["aux_skeletons"], reader.rows("skeletons", ep, frames).float() / 255.0)
        assert s["aux_skeleton_valid"].tolist() == [
            bool(v) and t + d <= L - 1 for v, d in zip(reader.rows("skeleton_valid", ep, frames).tolist(), off.tolist())
        ]
    assert drawn == [set(c) for c in choices]  # every folded frame is drawn somewhere


def test_draws_repeat_per_sample_and_epoch(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    a = WindowDataset(cfg, tiny_dataset, tiny_cache, seed=3)
    b = WindowDataset(cfg, tiny_dataset, tiny_cache, seed=3)
    same = [a[(i, 1)]["aux_offsets"].tolist() == b[(i, 1)]["aux_offsets"].tolist() for i in range(len(a))]
    assert all(same)  # a resumed run (same seed, epoch, sample) redraws the same offsets
    other = [a[(i, 1)]["aux_offsets"].tolist() != a[(i, 2)]["aux_offsets"].tolist() for i in range(len(a))]
    assert any(other)  # a new epoch draws afresh
