"""`futureduet data stats`: normalisation statistics of a dataset's actions and state.

Streams every episode once (float64 accumulation), checks each for NaN/inf and length mismatches
(reported with episode and file; skipped and listed only with `skip_bad=True`), and writes
`norm_stats.json` (docs/interfaces.md) to DATASET/meta/ by default, where the dataloader and
`futureduet train` pick it up and copy it into every checkpoint. The dataset writers (`sim demos`,
`data convert`) already write zscore statistics there (`write_dataset_stats`); this recomputes them.

Modes: one for all dimensions (`zscore`, `minmax`, `identity`) or a comma list with one per
dimension, e.g. LIBERO's "minmax,minmax,minmax,minmax,minmax,minmax,identity" (delta EEF
min/max-normalised, absolute gripper left as is). Fast-WAM uses zscore for RoboTwin and minmax for
LIBERO.
"""

from __future__ import annotations

from pathlib import Path

from futureduet.data.errors import BadEpisode, DataError
from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.data.normalization import Normalizer, StatsAccumulator, expand_modes


def dataset_stats(
    data_dir: str | Path,
    *,
    action_key: str = "action",
    state_key: str = "observation.state",
    action_mode: str = "zscore",
    state_mode: str = "zscore",
    skip_bad: bool = False,
) -> tuple[Normalizer, list[BadEpisode]]:
    ds = LeRobotDataset(data_dir)
    ds.require([action_key, state_key])
    acc = {"action": StatsAccumulator(ds.feature_dim(action_key)), "state": StatsAccumulator(ds.feature_dim(state_key))}
    expand_modes(action_mode, acc["action"].dim)  # fail on a bad mode string before reading anything
    expand_modes(state_mode, acc["state"].dim)
    bad: list[BadEpisode] = []
    for e in ds.episodes:
        try:
            tab = ds.table(e.index, [action_key, state_key])
            for name, key in (("action", action_key), ("state", state_key)):
                x = tab[key].reshape(len(tab[key]), -1)
                if x.shape[1] != acc[name].dim:
                    raise DataError(f"{key!r} is {x.shape[1]}-D, info.json says {acc[name].dim}", episode=e.index, file=e.data_file)
                acc[name].update(x)
        except DataError as err:
            if not skip_bad:
                raise
            bad.append(BadEpisode(e.index, err.file, err.reason))
    if acc["action"].count == 0:
        raise DataError("no usable episodes", file=ds.root)
    norm = Normalizer({"action": acc["action"].finish(action_mode), "state": acc["state"].finish(state_mode)})
    return norm, bad


def default_stats_path(data_dir: str | Path) -> Path:
    return Path(data_dir) / "meta" / "norm_stats.json"


def write_dataset_stats(data_dir: str | Path) -> Path:
    """zscore statistics of the LeRobot `action` / `observation.state` keys, written beside the data.

    Dataset writers (`sim demos`, `data convert`) call this so that a fresh dataset trains at once;
    `futureduet data stats` recomputes them with other modes or keys."""
    norm, _ = dataset_stats(data_dir)
    return norm.save(default_stats_path(data_dir))
