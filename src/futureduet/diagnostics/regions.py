"""Which context tokens show the task object (O), the executing robot (G) and the background.

The model resizes the main image to `cfg.main_image_size` without cropping (docs/interfaces.md),
so a mask at the dataset's resolution maps onto the main view's token grid by area: a token's
coverage is the fraction of its pixels inside the mask. Tokens are numbered as VideoDiT
patchifies one context frame, row-major over the full (possibly tiled) context grid; under the
unified pathway the main view is the top-left block of that grid (models/tiling.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class TokenGrid:
    rows: int  # the whole context frame's token grid
    cols: int
    main_rows: int  # the main view's block (top-left) of it
    main_cols: int

    @classmethod
    def from_config(cls, cfg) -> TokenGrid:
        _, ph, pw = cfg.video.patch_size
        h, w = cfg.latent_size
        factor_h, factor_w = cfg.codec.spatial_factor * ph, cfg.codec.spatial_factor * pw
        mh, mw = cfg.main_image_size
        return cls(h // ph, w // pw, mh // factor_h, mw // factor_w)

    @property
    def num_main(self) -> int:
        return self.main_rows * self.main_cols

    def main_index(self) -> torch.Tensor:
        """Context-token indices of the main-view tokens, row-major over the main block."""
        r, c = torch.meshgrid(torch.arange(self.main_rows), torch.arange(self.main_cols), indexing="ij")
        return (r * self.cols + c).flatten()

    def coverage(self, mask: np.ndarray) -> np.ndarray:
        """float (main_rows, main_cols) in [0, 1]: area fraction of each token inside `mask`
        (any (H, W) array, nonzero = inside, at the resolution of the main image)."""
        m = torch.as_tensor(np.asarray(mask) > 0, dtype=torch.float32)[None, None]
        return F.adaptive_avg_pool2d(m, (self.main_rows, self.main_cols))[0, 0].numpy()

    def tokens(self, coverage: np.ndarray, min_cover: float) -> torch.Tensor:
        """Context-token indices whose coverage is at least `min_cover` (> 0). A region smaller
        than that everywhere (a button far away, at 8x8 pixels per token) still gets the
        token(s) it covers most, so that it is only empty when the mask is."""
        if not 0.0 < min_cover <= 1.0:
            raise ValueError(f"min_cover must be in (0, 1], got {min_cover}")
        flat = coverage.reshape(-1)
        keep = flat >= min_cover
        if not keep.any() and flat.max() > 0:
            keep = flat >= flat.max()
        return self.main_index()[torch.as_tensor(keep)]

    def main_position(self, context_index: torch.Tensor) -> torch.Tensor:
        """Position (0 .. num_main-1) within the main block of context-token indices."""
        idx = torch.as_tensor(context_index, dtype=torch.long)
        return (idx // self.cols) * self.main_cols + idx % self.cols

    def centres(self) -> np.ndarray:
        """(num_main, 2) token centres (row, col) in token units, row-major."""
        r, c = np.meshgrid(np.arange(self.main_rows) + 0.5, np.arange(self.main_cols) + 0.5, indexing="ij")
        return np.stack([r.reshape(-1), c.reshape(-1)], axis=1)

    @property
    def diagonal(self) -> float:
        return float(np.hypot(self.main_rows, self.main_cols))


@dataclass(frozen=True)
class QueryRegions:
    """Token sets of one query. `object`/`robot` may overlap (the gripper holds the object);
    `background` is the rest of the main view."""

    object: torch.Tensor
    robot: torch.Tensor
    background: torch.Tensor
    object_coverage: np.ndarray  # (main_rows, main_cols), for the object centre


def query_regions(grid: TokenGrid, object_mask: np.ndarray, robot_map: np.ndarray, min_cover: float) -> QueryRegions:
    obj_cov = grid.coverage(object_mask)
    rob_cov = grid.coverage(robot_map)
    obj = grid.tokens(obj_cov, min_cover)
    rob = grid.tokens(rob_cov, min_cover)
    # Background: main-view tokens touched by neither region at all (not even partly).
    touched = (obj_cov.reshape(-1) > 0) | (rob_cov.reshape(-1) > 0)
    background = grid.main_index()[torch.as_tensor(~touched)]
    return QueryRegions(obj, rob, background, obj_cov)
