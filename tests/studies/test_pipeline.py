"""The typed pipeline: one skip/resume rule, norm stats written with every dataset, the demo composed of stages."""

import json
import shutil

import pytest

import futureduet
from futureduet import pipeline as pl
from futureduet.data.normalization import Normalizer
from futureduet.data.stats import dataset_stats


def _copy(src, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(src, dst)
    return dst


def test_sim_demos_write_norm_stats(quick_demos):
    data, _ = quick_demos
    written = Normalizer.load(data / "meta" / "norm_stats.json")
    assert written.to_dict() == dataset_stats(data)[0].to_dict()  # what `data stats` computes by default


def test_data_convert_writes_norm_stats(tmp_path):
    from test_converters import _libero_file  # tests/data is on sys.path (tests/conftest.py)

    from futureduet.data.convert_libero import convert_libero

    _libero_file(tmp_path / "a_demo.hdf5", (6, 4))
    convert_libero([tmp_path / "a_demo.hdf5"], tmp_path / "out")
    assert Normalizer.load(tmp_path / "out").to_dict() == dataset_stats(tmp_path / "out")[0].to_dict()


def test_train_computes_missing_norm_stats_and_says_so(tiny_dataset, tiny_cache, tmp_path, capsys):
    from futureduet.training.data import BatchStream

    data = _copy(tiny_dataset, tmp_path)
    (data / "meta" / "norm_stats.json").unlink()
    stream = BatchStream(futureduet.get_config("tiny"), batch_size=2, seed=0, rank=0, world=1, data=str(data),
                         cache=str(tiny_cache), num_workers=0)
    assert "was missing: computed zscore statistics" in capsys.readouterr().err
    assert stream.norm_stats == dataset_stats(data)[0].to_dict()
    with pytest.raises(FileNotFoundError, match="--norm-stats"):  # an explicit file must exist
        BatchStream(futureduet.get_config("tiny"), batch_size=2, seed=0, rank=0, world=1, data=str(data),
                    cache=str(tiny_cache), norm_stats=str(tmp_path / "nope.json"), num_workers=0)


def test_a_finished_stage_is_skipped_and_a_changed_one_runs(tiny_dataset, tmp_path, capsys):
    data = _copy(tiny_dataset, tmp_path)
    out = pl.stats(pl.StatsConfig(data=str(data)))["norm_stats"]
    stamp = out.stat().st_mtime_ns
    assert pl.stats(pl.StatsConfig(data=str(data)))["norm_stats"] == out
    assert out.stat().st_mtime_ns == stamp and "stats: done" in capsys.readouterr().out
    pl.stats(pl.StatsConfig(data=str(data), action_mode="minmax"))  # another key: the stage runs
    assert set(json.loads(out.read_text())["action"]["mode"]) == {"minmax"}


def test_a_stage_that_reruns_makes_its_readers_rerun(tiny_dataset, tmp_path):
    data = _copy(tiny_dataset, tmp_path)
    cfg = pl.CacheConfig(model=futureduet.get_config("tiny"), data=str(data), out=str(tmp_path / "cache"))
    pl.cache(cfg)
    first = pl.run_id(cfg.out, "cache")
    pl.cache(cfg)
    assert pl.run_id(cfg.out, "cache") == first  # skipped: same key
    (data / ".stage-demos.json").write_text(json.dumps({"key": {}, "run_id": "new", "outputs": {}}))
    pl.cache(cfg)  # the dataset it reads was re-made: the cache stage runs again
    assert pl.run_id(cfg.out, "cache") != first


def test_a_killed_cache_build_is_finished(tiny_dataset, tmp_path):
    from futureduet.targets.build import build_cache, verify_cache

    cfg = futureduet.get_config("tiny")
    out = tmp_path / "cache"
    build_cache(cfg, tiny_dataset, out, episodes_per_shard=2, rank=0, world=1)
    shard = min((out / "shards").glob("*.safetensors"))
    shard.unlink()  # killed part-way: cache.json is written first, this shard never was
    assert verify_cache(out, cfg, tiny_dataset)
    pl.cache(pl.CacheConfig(model=cfg, data=str(tiny_dataset), out=str(out), episodes_per_shard=2))
    assert verify_cache(out, cfg, tiny_dataset) == []


@pytest.mark.slow
def test_demo_runs_its_stages_and_skips_them_on_rerun(tmp_path, capsys):
    from futureduet.demo import main as demo

    args = ["--out", str(tmp_path / "d"), "--episodes", "1", "--teacher-steps", "2", "--train-steps", "2",
            "--batch-size", "2", "--eval-episodes", "1"]
    assert demo(args) == 0
    root = tmp_path / "d"
    report = (root / "run" / "report.md").read_text()
    assert "| train |" in report and "| drawer-close |" in report and (root / "run" / "losses.png").is_file()
    assert (root / "data" / "meta" / "norm_stats.json").is_file()
    assert list(json.loads((root / "timings.json").read_text())["stages_s"]) == \
        ["demos", "teacher", "cache", "train", "eval"]
    model = root / "run" / "deployed" / "model.safetensors"
    stamp = model.stat().st_mtime_ns
    capsys.readouterr()
    assert demo(args) == 0
    out = capsys.readouterr().out
    assert all(f"{s}: done in" in out for s in ("demos", "teacher", "cache", "train", "eval"))
    assert model.stat().st_mtime_ns == stamp
