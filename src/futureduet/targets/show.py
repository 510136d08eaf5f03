"""`futureduet cache show`: one PNG contact sheet of an episode and its cached targets.

Rows are evenly spaced frames of the episode. Columns: the main camera; the main camera with the
interaction masks overlaid (object red, target region green); with the skeleton map overlaid
(yellow); each wrist camera; and the cached video latent of the window starting at that frame,
decoded back to pixels where the codec has a decoder (the pixel codec's exact inverse, or the Wan
VAE decoder), showing the context frame and the last future frame side by side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from futureduet.data.errors import DataError
from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.targets.cache_reader import open_cache
from futureduet.targets.shards import read_cache_meta


def _resize(img: np.ndarray, hw) -> np.ndarray:
    x = torch.as_tensor(img).permute(2, 0, 1)[None].float()
    x = F.interpolate(x, size=tuple(hw), mode="bilinear", antialias=True, align_corners=False)
    return x[0].permute(1, 2, 0).clamp(0, 255).byte().numpy()


def _overlay(img: np.ndarray, layer: np.ndarray, color, alpha: float = 0.5) -> np.ndarray:
    """layer (h, w) in [0, 1] at any size -> blended onto img (H, W, 3)."""
    lay = F.interpolate(torch.as_tensor(layer, dtype=torch.float32)[None, None], size=img.shape[:2], mode="bilinear",
                        align_corners=False)[0, 0].numpy()[..., None]
    return (img * (1 - alpha * lay) + np.asarray(color, np.float32) * alpha * lay).clip(0, 255).astype(np.uint8)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    ImageDraw.Draw(im).text((2, 1), text, fill=(255, 255, 255))
    return np.asarray(im)


def show_episode(path, episode: int, out, *, cache=None, config=None, rows: int = 6, tile: int = 96) -> Path:
    path = Path(path)
    if (path / "cache.json").is_file():  # given a cache: its dataset is recorded in cache.json
        cache = path
        dataset = read_cache_meta(path).get("dataset")
        if not isinstance(dataset, str):
            raise DataError("cache.json does not name its dataset: give the dataset directory and --cache CACHE",
                            file=path / "cache.json")
        path = Path(dataset)
    ds = LeRobotDataset(path)
    ep = ds.episode(episode)
    main_key = config.main_camera_key if config is not None else (ds.video_keys + ds.image_keys)[0]
    wrist_keys = [k for k in (config.wrist_camera_keys if config is not None else ds.video_keys[1:]) if k in ds.features]
    ts = np.unique(np.linspace(0, ep.length - 1, rows).round().astype(int))
    main = ds.frames(episode, main_key, ts)
    wrists = {k: ds.frames(episode, k, ts) for k in wrist_keys}
    reader, codec = None, None
    if cache is not None:
        reader = open_cache(cache, lengths={e.index: e.length for e in ds.episodes}, check=False)
        if episode not in reader.where:
            raise DataError("episode is not in the cache (skipped as bad, or not built)", episode=episode, file=cache)
        if config is not None:
            from futureduet.models.codec import build_codec

            codec = build_codec(config.codec).eval()
    targets = reader.meta["config_fields"]["targets"] if reader else []
    sheet = []
    for r, t in enumerate(ts):
        base = _resize(main[r], (tile, tile))
        cells = [_label(base, f"t={t}")]
        if "masks" in targets:
            m = reader.rows("masks", episode, [t])[0].float().numpy()
            o = _overlay(base, m[0], (255, 0, 0))
            if m.shape[0] > 1:
                o = _overlay(o, m[1], (0, 255, 0))
            cells.append(_label(o, "masks"))
        if "skeletons" in targets:
            s = reader.rows("skeletons", episode, [t])[0, 0].float().numpy() / 255.0
            cells.append(_label(_overlay(base, s, (255, 255, 0), 0.8), "skeleton"))
        for k in wrist_keys:
            cells.append(_label(_resize(wrists[k][r], (tile, tile)), k.split(".")[-1]))
        if reader is not None and codec is not None and hasattr(codec, "decode"):
            z = reader.rows("video_latents", episode, [t]).float()
            try:
                v = codec.decode(z)[0]  # (3, T, H, W) in [-1, 1]
                for j, name in ((0, "latent ctx"), (v.shape[1] - 1, "latent fut")):
                    img = ((v[:, j].permute(1, 2, 0) + 1) * 127.5).clamp(0, 255).byte().numpy()
                    cells.append(_label(_resize(img, (tile, tile * img.shape[1] // img.shape[0])), name))
            except RuntimeError:  # a deployed codec without decoder: nothing to show
                pass
        sheet.append(np.concatenate(cells, 1))
    width = max(row.shape[1] for row in sheet)
    sheet = [np.pad(row, ((0, 0), (0, width - row.shape[1]), (0, 0))) for row in sheet]
    from PIL import Image

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(sheet, 0)).save(out)
    return out
