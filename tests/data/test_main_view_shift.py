"""MainViewShift: shifting cached pixel-codec latents equals encoding shifted frames, tiles move on
their own, the aux maps move with the image, and a learned VAE is refused."""

import dataclasses

import pytest
import torch

import futureduet
from futureduet.data.transforms import MainViewShift, shift_image
from futureduet.models.codec import PixelSpaceCodec
from futureduet.models.tiling import tile_views


def test_shift_image_moves_content_down_and_right():
    x = torch.zeros(1, 1, 6, 6)
    x[..., 2, 3] = 1.0
    y = shift_image(x, 1, -2, mode="zeros")
    assert y[0, 0, 3, 1] == 1.0 and y.sum() == 1.0
    edge = torch.arange(6.0).view(1, 1, 1, 6).expand(1, 1, 6, 6)
    assert torch.equal(shift_image(edge, 0, 2)[0, 0, 0], torch.tensor([0.0, 0, 0, 1, 2, 3]))  # replicate fill


@pytest.mark.parametrize("preset", ["tiny", "fastwam-tiny", "fastwam-tiny-bimanual"])
def test_shifted_latents_are_the_latents_of_shifted_frames(preset):
    cfg = futureduet.get_config(preset)
    codec = PixelSpaceCodec(cfg.codec)
    aug = MainViewShift(cfg)
    g = torch.Generator().manual_seed(0)
    h, w = cfg.main_image_size
    T = 1 + 2 * cfg.codec.temporal_factor
    main = torch.rand(T, 3, h, w, generator=g) * 2 - 1
    wrists = torch.rand(T, cfg.wrist.num_views, 3, *cfg.wrist.image_size, generator=g) * 2 - 1
    unified = cfg.wrist.pathway == "unified"
    video = tile_views(main, wrists) if unified else main  # (T, 3, H, W)
    shifts = [(2, -4), (-2, 2), (4, 0)][: len(aug.regions)]
    assert len(aug.regions) == (1 + cfg.wrist.num_views if unified else 1)
    moved = video.clone()
    for (top, left, rh, rw), (dy, dx) in zip(aug.regions, shifts):
        moved[..., top : top + rh, left : left + rw] = shift_image(video[..., top : top + rh, left : left + rw], dy, dx)
    z = codec.encode(video.transpose(0, 1)[None])[0]  # (C, t, h/f, w/f)
    expect = codec.encode(moved.transpose(0, 1)[None])[0]
    assert torch.allclose(aug.latents(z, shifts), expect, atol=1e-6)
    assert not torch.allclose(z, expect)
    # float16, as the cache stores them: the shift only moves values, so it stays exact
    assert torch.equal(aug.latents(z.half(), shifts), expect.half())


def test_draws_are_multiples_of_the_map_step_and_maps_follow_the_image():
    cfg = futureduet.get_config("tiny")  # 64x64 main view, 32x32 maps: step 2
    aug = MainViewShift(cfg)
    assert aug.step == 2 and aug.pad == 4
    draws = {s for i in range(200) for s in aug.draw(torch.Generator().manual_seed(i))}
    assert draws <= {(dy, dx) for dy in (-4, -2, 0, 2, 4) for dx in (-4, -2, 0, 2, 4)} and len(draws) > 10
    m = torch.zeros(3, 2, 32, 32)
    m[:, 0, 10:14, 20:24] = 1  # an object's mask over the image's pixels 20:28, 40:48
    moved = aug.maps(m, (4, -2))
    assert moved[:, 0, 12:16, 19:23].sum() == 3 * 16 and moved.sum() == m.sum()


def test_a_learned_vae_is_refused_and_train_wires_the_switch(tiny_dataset, tiny_cache):
    cfg = futureduet.get_config("tiny")
    vae = dataclasses.replace(cfg, codec=dataclasses.replace(cfg.codec, kind="wan_vae"))
    with pytest.raises(ValueError, match="exact only for the pixel codec"):
        MainViewShift(vae)
    from futureduet.training.data import BatchStream

    def stream(**kw):
        return BatchStream(cfg, batch_size=2, seed=3, rank=0, world=1, data=str(tiny_dataset),
                           cache=str(tiny_cache), num_workers=0, **kw)

    a, b = stream().next(0), stream(augment_main=True).next(0)
    changed = {k for k in a if not torch.equal(a[k], b[k])}
    assert "video_latents" in changed and changed <= {"video_latents", "aux_masks", "aux_skeletons"}
    assert torch.equal(stream(augment_main=True).next(0)["video_latents"], b["video_latents"])  # reproducible
