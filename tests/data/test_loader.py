"""Dataloader batches match config.fake_batch; deterministic shuffling; stale caches refused."""

import dataclasses

import numpy as np
import pytest
import torch

import futureduet
from futureduet.data.errors import StaleCacheError
from futureduet.data.loader import EpochSampler
from futureduet.models.validation import check_batch
from futureduet.samples import WindowDataset, build_dataloader


def test_batches_match_fake_batch(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    dl = build_dataloader(cfg, tiny_dataset, tiny_cache, batch_size=4, num_workers=0)
    batch = next(iter(dl))
    fake = cfg.fake_batch(4)
    assert set(batch) == set(fake)
    for k, v in fake.items():
        assert batch[k].shape == v.shape and batch[k].dtype == v.dtype, k
    check_batch(cfg, batch)
    assert len(dl.dataset) == 20 + 13 + 9


def test_sample_contents_at_episode_end(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    ds = WindowDataset(cfg, tiny_dataset, tiny_cache)
    i = int(np.nonzero((ds.samples[:, 0] == 2) & (ds.samples[:, 1] == 8))[0][0])  # last frame of episode 2
    s = ds[i]
    assert s["action_mask"].tolist() == [True] + [False] * 15
    assert s["video_frame_mask"].tolist() == [True, False, False]
    assert not s["aux_skeleton_valid"].any() and not s["aux_mask_valid"].any()
    assert not s["wrist_latent_mask"].any()
    s0 = ds[0]  # episode 0, t=0: everything real; mask channel 1 ("target") undefined for this task
    assert s0["action_mask"].all() and s0["video_frame_mask"].all()
    assert s0["aux_mask_valid"].tolist() == [[True, False], [True, False]]
    assert s0["aux_masks"][0, 0].sum() > 0 and s0["aux_skeletons"].max() > 0.5
    # actions are normalised with the dataset stats and padded with the last real action
    raw = ds.ds.vector(2, "action")
    np.testing.assert_allclose(ds.norm.unnormalize("action", s["actions"].numpy()), np.repeat(raw[-1:], 16, 0), atol=1e-5)


def test_shuffle_is_deterministic_and_ranks_disjoint():
    a = EpochSampler(50, seed=3)
    b = EpochSampler(50, seed=3)
    assert list(a) == list(b)
    a.set_epoch(1)
    assert [i for i, _ in a] != [i for i, _ in b] and sorted(i for i, _ in a) == list(range(50))
    r = [{i for i, _ in EpochSampler(50, seed=3, rank=k, world=3, drop_last=True)} for k in range(3)]
    assert not (r[0] & r[1]) and not (r[1] & r[2]) and all(len(x) == 16 for x in r)


def test_workers_give_the_same_batches(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    kw = {"batch_size": 5, "seed": 1, "epoch": 2, "augment": True}
    b0 = list(build_dataloader(cfg, tiny_dataset, tiny_cache, num_workers=0, **kw))
    b2 = list(build_dataloader(cfg, tiny_dataset, tiny_cache, num_workers=2, **kw))
    assert len(b0) == len(b2) == 8
    for x, y in zip(b0, b2):
        for k in x:
            torch.testing.assert_close(x[k], y[k])


def test_stale_cache_is_refused(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    other = dataclasses.replace(cfg, aux=dataclasses.replace(cfg.aux, map_size=(16, 16)))
    with pytest.raises(StaleCacheError, match=r"stale.*map_size"):
        build_dataloader(other, tiny_dataset, tiny_cache, batch_size=2, num_workers=0)


@pytest.mark.parametrize("make", [
    lambda: futureduet.get_config("fastwam-tiny"),  # unified: views tiled before the codec
    lambda: futureduet.configs.presets.variant(futureduet.get_config("tiny"), wrist_target="rgb", main_targets=("rgb",)),
])
def test_other_pathways_match_fake_batch(make, tiny_dataset, tmp_path):
    from futureduet.targets.build import build_cache

    cfg = make()
    build_cache(cfg, tiny_dataset, tmp_path / "c", episodes_per_shard=3, rank=0, world=1)
    batch = next(iter(build_dataloader(cfg, tiny_dataset, tmp_path / "c", batch_size=3, num_workers=0)))
    fake = cfg.fake_batch(3)
    assert {k: (v.shape, v.dtype) for k, v in batch.items()} == {k: (v.shape, v.dtype) for k, v in fake.items()}


def test_wrist_frame_cache_holds_every_episode_that_fits(tiny_dataset, tiny_cache, monkeypatch):
    """Decoded wrist videos are kept for all episodes when they fit FRAME_CACHE_BYTES (each is then
    decoded once per worker), else 16; the samples are the same either way."""
    from futureduet import samples

    cfg = futureduet.get_config("tiny")
    auto = WindowDataset(cfg, tiny_dataset, tiny_cache)
    n_eps = len({int(e) for e, _ in auto.samples})
    assert auto.ds._frames.capacity == n_eps * len(cfg.wrist_camera_keys[: cfg.wrist.num_views])
    small = WindowDataset(cfg, tiny_dataset, tiny_cache, frame_cache=1)
    for i in (0, len(auto) - 1, 3):
        a, b = auto[i], small[i]
        assert all(torch.equal(a[k], b[k]) for k in a)
    monkeypatch.setattr(samples, "FRAME_CACHE_BYTES", 1)
    assert WindowDataset(cfg, tiny_dataset, tiny_cache).ds._frames.capacity == 16
