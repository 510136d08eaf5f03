"""The mask/skeleton predictions cover the region their cached targets cover: the main camera.

With tiled (unified) views the VideoDiT token grid holds the main view and the wrist tiles, while
the cached targets are maps of the main view alone. Each map pixel must therefore be computed from
the main-view tokens at the same place, and never from a wrist tile.
"""

import pytest
import torch

import futureduet as fd
from futureduet.configs.presets import variant

# (preset, map corner) pairs where the old whole-grid decoding put the corner inside a wrist tile:
# one wrist view sits right of the main view, two sit below it.
CASES = [("fastwam-tiny", (0, -1)), ("fastwam-tiny-bimanual", (-1, 0))]


def _decoder_input_grads(cfg, pixel):
    """|d map[pixel] / d tokens| of the last decoder input over the full (tiled) token grid (h, w)."""
    torch.manual_seed(0)
    model = cfg.create_model().train()
    seen = {}
    joint = model._joint

    def spy(*args, **kwargs):
        xf, xa, feats = joint(*args, **kwargs)
        seen["feats"] = feats
        return xf, xa, feats

    model._joint = spy
    out = model.training_predictions(cfg.fake_batch(1), generator=torch.Generator().manual_seed(0))
    maps = out["maps"]["mask"]  # (1, K, C, H_m, W_m)
    assert tuple(maps.shape[-2:]) == tuple(cfg.aux.map_size)
    target = maps[0, 0, 0].sum() if pixel is None else maps[0, 0, 0, pixel[0], pixel[1]]
    (g,) = torch.autograd.grad(target, seen["feats"][-1])
    h, w = cfg.latent_size[0] // cfg.video.patch_size[1], cfg.latent_size[1] // cfg.video.patch_size[2]
    g = g[0].abs().sum(-1).unflatten(0, (cfg.num_future_latent_frames, h, w))[0]  # first future frame
    return g, model.main_view_token_mask().view(h, w)


@pytest.mark.parametrize("name,corner", CASES)
def test_unified_maps_never_read_the_wrist_tiles(name, corner):
    cfg = variant(fd.get_config(name), main_targets=("rgb", "mask"))
    g, main = _decoder_input_grads(cfg, None)
    assert g[main].sum() > 0
    assert float(g[~main].abs().max()) == 0.0


@pytest.mark.parametrize("name,corner", CASES)
def test_a_map_corner_is_computed_from_the_same_corner_of_the_main_view(name, corner):
    cfg = variant(fd.get_config(name), main_targets=("rgb", "mask"))
    g, main = _decoder_input_grads(cfg, corner)
    mh, mw = int(main.any(1).sum()), int(main.any(0).sum())  # main-view token grid (top-left of the tiles)
    rows = slice(mh // 2, mh) if corner[0] < 0 else slice(0, mh // 2)
    cols = slice(mw // 2, mw) if corner[1] < 0 else slice(0, mw // 2)
    # The decoder's coarsest input has a receptive field of about a quadrant: most of the corner
    # pixel's gradient (over the whole tiled grid) must come from that quadrant of the main view.
    assert g[rows, cols].sum() > 0.5 * g.sum(), g


def test_separate_pathway_decodes_the_whole_grid():
    cfg = fd.get_config("tiny")
    g, main = _decoder_input_grads(cfg, None)
    assert bool(main.all()) and bool((g > 0).all())
