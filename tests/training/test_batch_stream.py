"""BatchStream with loader workers: the workers persist for the run (their decoded-frame caches
survive epochs), and the batches are still exactly the in-process ones, epoch after epoch and
after a mid-epoch `load_state` (resume)."""

import torch

import futureduet
from futureduet.training.data import BatchStream


def _stream(data, cache, workers):
    return BatchStream(futureduet.get_config("tiny"), batch_size=2, seed=3, rank=0, world=1, data=str(data),
                       cache=str(cache), num_workers=workers)


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_worker_stream_equals_in_process_stream_over_epochs_and_resume(tiny_dataset, tiny_cache):
    ref, par = _stream(tiny_dataset, tiny_cache, 0), _stream(tiny_dataset, tiny_cache, 1)
    assert par.loader.persistent_workers and not ref.loader.persistent_workers
    n = 2 * ref.batches_per_epoch + 1  # into a third epoch
    for step in range(n):
        _same(ref.next(step), par.next(step))
    first_iter = par._it
    assert ref.state() == par.state() and ref.state()["epoch"] == 2
    state = {"epoch": 1, "batch": 1}  # resume mid-epoch: both re-create their iterators
    ref.load_state(state), par.load_state(state)
    for step in range(ref.batches_per_epoch):
        _same(ref.next(step), par.next(step))
    # the same worker processes served every epoch: the loader reset its iterator, did not re-fork
    assert par._it is first_iter


def test_augment_wrist_changes_only_the_wrist_frames(tiny_dataset, tiny_cache):
    plain = _stream(tiny_dataset, tiny_cache, 0)
    aug = BatchStream(futureduet.get_config("tiny"), batch_size=2, seed=3, rank=0, world=1, data=str(tiny_dataset),
                      cache=str(tiny_cache), num_workers=0, augment_wrist=True)
    a, b = plain.next(0), aug.next(0)
    assert a.keys() == b.keys()
    assert not torch.equal(a["wrist_images"], b["wrist_images"])
    assert b["wrist_images"].min() >= -1 and b["wrist_images"].max() <= 1
    for k in a.keys() - {"wrist_images"}:
        assert torch.equal(a[k], b[k]), k  # targets, actions, main-view latents: untouched


def test_augment_wrist_needs_a_separate_wrist_pathway(tiny_dataset, tiny_cache):
    import pytest

    with pytest.raises(ValueError, match="no separate wrist pathway"):
        BatchStream(futureduet.get_config("fastwam-tiny"), batch_size=2, seed=3, rank=0, world=1,
                    data=str(tiny_dataset), cache=str(tiny_cache), num_workers=0, augment_wrist=True)
