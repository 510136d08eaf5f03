"""Token regions and the readout metrics on hand-made attention maps (no model needed)."""

import math

import numpy as np
import pytest
import torch

from futureduet.configs import get_config
from futureduet.diagnostics.readout import main_view_attention, readout_metrics
from futureduet.diagnostics.regions import QueryRegions, TokenGrid, query_regions


@pytest.mark.parametrize("preset", ["tiny", "fastwam-tiny"])
def test_main_tokens_match_the_models_main_view_mask(preset):
    cfg = get_config(preset)
    grid = TokenGrid.from_config(cfg)
    model = cfg.create_model()
    expected = torch.nonzero(model.main_view_token_mask()).flatten()
    assert torch.equal(grid.main_index(), expected)
    assert grid.rows * grid.cols == model.main_view_token_mask().numel()
    if cfg.wrist.pathway == "unified":  # the wrist views are tiled beside/below: the main block is smaller
        assert grid.num_main < grid.rows * grid.cols


def test_coverage_maps_pixels_to_tokens_by_area():
    grid = TokenGrid(rows=4, cols=8, main_rows=4, main_cols=4)  # a unified-like grid
    mask = np.zeros((64, 64), dtype=np.uint8)
    mask[:32, :32] = 1  # top-left quarter of the main image
    cov = grid.coverage(mask)
    assert cov.shape == (4, 4)
    np.testing.assert_allclose(cov[:2, :2], 1.0)
    assert cov[2:].sum() == 0 and cov[:, 2:].sum() == 0
    # Context indices step by the full grid's width (8), not the main block's (4).
    assert grid.tokens(cov, 0.5).tolist() == [0, 1, 8, 9]
    assert grid.main_position(grid.tokens(cov, 0.5)).tolist() == [0, 1, 4, 5]


def test_a_tiny_region_keeps_its_best_covered_token():
    grid = TokenGrid(4, 4, 4, 4)
    mask = np.zeros((64, 64), dtype=np.uint8)
    mask[40, 20] = 1  # one pixel: 1/256 of token (2, 1)
    assert grid.tokens(grid.coverage(mask), 0.2).tolist() == [2 * 4 + 1]
    assert grid.tokens(grid.coverage(np.zeros((64, 64))), 0.2).numel() == 0


def _regions(grid):
    obj = np.zeros((64, 64))
    obj[:16, :16] = 1  # token 0
    robot = np.zeros((64, 64))
    robot[48:, 48:] = 1  # token 15
    return query_regions(grid, obj, robot, 0.5)


def test_uniform_attention_reads_every_region_by_its_size():
    grid = TokenGrid(4, 4, 4, 4)
    r = _regions(grid)
    m = readout_metrics(np.full(16, 1 / 16), r, grid)
    assert m["RR_O"] == pytest.approx(1.0) and m["RR_G"] == pytest.approx(1.0)
    # Uniform attention is centred on the grid centre (2, 2); the object's centre is (0.5, 0.5).
    assert m["OCE"] == pytest.approx(math.hypot(1.5, 1.5) / math.hypot(4, 4))


def test_attention_on_the_object_raises_rr_o_and_aligns_its_centre():
    grid = TokenGrid(4, 4, 4, 4)
    r = _regions(grid)
    attn = np.full(16, 0.1 / 15)
    attn[0] = 0.9
    m = readout_metrics(attn, r, grid)
    assert m["RR_O"] == pytest.approx(0.9 / (0.1 / 15))
    assert m["RR_G"] == pytest.approx(1.0)
    assert m["OCE"] < 0.05


def test_empty_regions_give_nan_not_an_error():
    grid = TokenGrid(4, 4, 4, 4)
    empty = QueryRegions(torch.empty(0, dtype=torch.long), torch.tensor([5]), grid.main_index()[6:],
                         np.zeros((4, 4)))
    m = readout_metrics(np.full(16, 1 / 16), empty, grid)
    assert math.isnan(m["RR_O"]) and math.isnan(m["OCE"]) and m["RR_G"] == pytest.approx(1.0)


def test_attention_map_is_renormalised_over_the_main_view():
    grid = TokenGrid(rows=4, cols=8, main_rows=4, main_cols=4)
    probs = torch.rand(2, 2, 1, 3, 5, 32)
    probs = probs / probs.sum(-1, keepdim=True)
    a = main_view_attention(probs, grid)
    assert a.shape == (16,) and a.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="one query"):
        main_view_attention(probs[:, :, :, 0], grid)
