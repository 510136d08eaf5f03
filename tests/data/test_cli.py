"""`futureduet data stats` from the command-line entry point, including bad input (exit 2)."""


import fake_lerobot as fl
import numpy as np

from futureduet.data import cli
from futureduet.data.normalization import Normalizer


def test_stats_per_dimension_modes(tmp_path, capsys):
    fl.write_dataset(tmp_path / "ds", lengths=(9, 7))
    assert cli.main(["stats", str(tmp_path / "ds"), "--action-mode", "minmax,minmax,minmax,identity"]) == 0
    n = Normalizer.load(tmp_path / "ds")
    assert n.stats["action"].mode == ("minmax", "minmax", "minmax", "identity")
    assert n.stats["state"].mode == ("zscore",) * 4
    y = n.normalize("action", _actions(tmp_path / "ds"))
    assert np.isclose(y[:, :3].min(), -1) and np.isclose(y[:, :3].max(), 1)


def _actions(root):
    from futureduet.data.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(root)
    return np.concatenate([ds.vector(e.index, "action") for e in ds.episodes])


def test_stats_bad_episode_exit_code_and_skip(tmp_path, capsys):
    eps = fl.make_episodes((6, 6, 5))
    eps[1]["state"][2, 0] = np.inf
    fl.write_dataset(tmp_path / "ds", episodes=eps)
    assert cli.main(["stats", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert "episode 1" in err and "file-000.parquet" in err and "observation.state" in err
    assert cli.main(["stats", str(tmp_path / "ds"), "--skip-bad-episodes", "--action-mode", "bogus"]) == 2
    assert cli.main(["stats", str(tmp_path / "ds"), "--skip-bad-episodes"]) == 0
    captured = capsys.readouterr()
    assert "skipped episode 1" in captured.err and "skipped 1 bad episode" in captured.out


def test_show_moved_to_cache_show(tmp_path, capsys):
    assert cli.main(["show", str(tmp_path), "--episode", "0", "--out", str(tmp_path / "x.png")]) == 2
    assert "futureduet cache show" in capsys.readouterr().err


def test_stats_reads_the_model_keys_with_the_common_grammar(tmp_path, capsys):
    fl.write_dataset(tmp_path / "ds", lengths=(9, 7))
    assert cli.main(["stats", str(tmp_path / "ds"), "--config", "tiny", "--model.action-key", "nope"]) == 2
    assert "nope" in capsys.readouterr().err
    assert cli.main(["stats", str(tmp_path / "ds"), "--config", "tiny", "--model.action-key", "action"]) == 0
