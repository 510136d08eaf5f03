"""Cache build, kill and resume (byte-identical), verify catching corruption and staleness."""

import dataclasses
import json
import os
from pathlib import Path

import fake_lerobot as fl
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import futureduet
from futureduet.data.errors import DataError
from futureduet.targets import cli
from futureduet.targets.build import build_cache, verify_cache


def _files(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _killed_build(data, out):
    import torch

    torch.set_num_threads(1)  # an OpenMP pool inherited through fork must not be used
    os.environ["FUTUREDUET_CACHE_KILL_AFTER"] = "shard-00000"
    build_cache(futureduet.get_config("tiny"), data, out, episodes_per_shard=2, rank=0, world=1)


def test_resume_after_kill_is_byte_identical(tiny_dataset, tiny_cache, tmp_path):
    import multiprocessing as mp

    out = tmp_path / "killed"
    # A forked child (cheap: modules and the text encoder are already loaded) SIGKILLs itself
    # right after writing the first shard, like a node dying mid-build.
    p = mp.get_context("fork").Process(target=_killed_build, args=(tiny_dataset, out))
    p.start()
    p.join(300)
    assert p.exitcode == -9
    assert (out / "shards" / "shard-00000.json").is_file() and not (out / "shards" / "shard-00001.json").exists()
    assert verify_cache(out) == ["shard-00001.json: missing (shard not built)"]
    # a half-written file from another crash: no manifest, so it must be rebuilt, not trusted
    (out / "shards" / "shard-00001.safetensors").write_bytes(b"garbage")
    summary = build_cache(futureduet.get_config("tiny"), tiny_dataset, out, episodes_per_shard=2, rank=0, world=1)
    assert summary["built"] == ["shard-00001"]
    assert _files(out) == _files(tiny_cache)


def test_resume_after_exception_and_rank_split(tiny_dataset, tiny_cache, tmp_path, monkeypatch):
    cfg = futureduet.get_config("tiny")
    out = tmp_path / "c"
    monkeypatch.setenv("FUTUREDUET_CACHE_FAIL_AFTER", "shard-00000")
    with pytest.raises(RuntimeError, match="injected"):
        build_cache(cfg, tiny_dataset, out, episodes_per_shard=2, rank=0, world=1)
    monkeypatch.delenv("FUTUREDUET_CACHE_FAIL_AFTER")
    # two ranks finish it: rank 1 owns shard 1, rank 0 skips its finished shard 0
    assert build_cache(cfg, tiny_dataset, out, episodes_per_shard=2, rank=1, world=2)["built"] == ["shard-00001"]
    assert build_cache(cfg, tiny_dataset, out, episodes_per_shard=2, rank=0, world=2)["built"] == []
    assert _files(out) == _files(tiny_cache)


def test_verify_catches_flipped_byte_truncation_and_stale_config(tiny_dataset, tiny_cache, tmp_path, capsys):
    import shutil

    c = tmp_path / "c"
    shutil.copytree(tiny_cache, c)
    cfg = futureduet.get_config("tiny")
    assert verify_cache(c, cfg, tiny_dataset) == []
    f = c / "shards" / "shard-00001.safetensors"
    b = bytearray(f.read_bytes())
    b[len(b) // 2] ^= 0x01
    f.write_bytes(bytes(b))
    assert verify_cache(c) == ["shard-00001.safetensors: checksum mismatch (file corrupted after it was written)"]
    f.write_bytes(bytes(b[:-10]))
    assert "truncated" in verify_cache(c)[0]
    stale = dataclasses.replace(cfg, horizon=8, video_stride=2)
    probs = verify_cache(tiny_cache, stale)
    assert probs and "stale" in probs[0] and "horizon" in probs[0]
    assert cli.main(["verify", str(c)]) == 1
    err = capsys.readouterr().err
    assert "shard-00001.safetensors" in err and "truncated" in err
    assert cli.main(["verify", str(tiny_cache), "--config", "tiny", "--data", str(tiny_dataset)]) == 0


def test_verify_catches_changed_dataset(tiny_cache, tiny_dataset, tmp_path):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(tiny_dataset, ds)
    p = ds / "data" / "chunk-000" / "file-000.parquet"
    t = pq.read_table(p)
    s = t.column("observation.state").to_pylist()
    s[25][0] += 0.5  # episode 1
    pq.write_table(t.set_column(t.column_names.index("observation.state"), "observation.state",
                                pa.array(s, pa.list_(pa.float32()))), p)
    probs = verify_cache(tiny_cache, futureduet.get_config("tiny"), ds)
    assert probs == ["shard-00000.json: stale: episodes [0, 1] changed in the dataset since the cache was built"]


def test_bad_episode_fails_or_is_skipped_and_listed(tmp_path):
    from futureduet.data.stats import dataset_stats
    from futureduet.samples import WindowDataset

    eps = fl.make_episodes((8, 6, 7))
    fl.write_dataset(tmp_path / "ds", episodes=eps)
    v = tmp_path / "ds" / "videos" / "observation.images.wrist" / "chunk-000" / "file-000.mp4"
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    # cut the wrist video after episode 1: episode 2's frames are missing
    import av

    frames = []
    with av.open(str(v)) as c:
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)][:14]
    fl.write_mp4(v, np.stack(frames), info["fps"])
    cfg = futureduet.get_config("tiny").replace(main_targets=("rgb",))
    with pytest.raises(DataError, match=r"episode 2.*file-000\.mp4"):
        build_cache(cfg, tmp_path / "ds", tmp_path / "c1", rank=0, world=1)
    build_cache(cfg, tmp_path / "ds", tmp_path / "c2", rank=0, world=1, skip_bad=True)
    norm, _ = dataset_stats(tmp_path / "ds")
    wd = WindowDataset(cfg, tmp_path / "ds", tmp_path / "c2", normalizer=norm)
    assert len(wd) == 14 and [b["episode"] for b in wd.skipped] == [2]
    assert "file-000.mp4" in wd.skipped[0]["file"]


def test_stale_config_names_only_the_fields_that_changed(tiny_cache, tmp_path, capsys):
    # Tuple fields (codec, teacher) read back from cache.json as lists once looked changed too.
    assert cli.main(["verify", str(tiny_cache), "--config", "tiny", "--model.horizon", "8", "--no-checksum"]) == 1
    err = capsys.readouterr().err
    assert "fields that differ now: ['horizon']" in err, err


def test_a_teacher_that_does_not_exist_is_missing_not_a_stale_cache(tiny_cache, tmp_path, capsys):
    nope = tmp_path / "no-teacher"
    assert cli.main(["verify", str(tiny_cache), "--config", "tiny", "--teacher", str(nope), "--no-checksum"]) == 2
    err = capsys.readouterr().err
    assert f"--teacher {nope}: no such directory" in err and "stale" not in err, err
    # The build refuses it before any model loads (it was a transformers OSError traceback).
    assert cli.main(["--config", "tiny", "--data", str(tmp_path), "--out", str(tmp_path / "c"), "--teacher", str(nope)]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert cli.main(["verify", str(tiny_cache), "--teacher", str(tmp_path)]) == 2  # a model field: needs --config
    assert "needs --config" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("name", "text", "words"),
    [("cache.json", "{bad", "not valid JSON"), ("cache.json", "[1, 2]", "not a JSON object"),
     ("cache.json", '{"shards": 3}', "lacks a config_fingerprint"),
     ("cache.json", '{"config_fingerprint": "x", "shards": [{"index": "0"}]}', "valid shard plan")],
)
def test_a_damaged_cache_json_is_a_one_line_error(tiny_cache, tmp_path, capsys, name, text, words):
    import shutil

    c = tmp_path / "c"
    shutil.copytree(tiny_cache, c)
    (c / name).write_text(text)
    assert cli.main(["verify", str(c)]) == 2
    err = capsys.readouterr().err
    assert words in err and str(c / name) in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(DataError, match=words):  # training's reader says the same
        from futureduet.targets.cache_reader import CacheReader

        CacheReader(c)


def test_damaged_text_json_and_manifest_are_problems_of_verify(tiny_cache, tmp_path):
    import shutil

    c = tmp_path / "c"
    shutil.copytree(tiny_cache, c)
    (c / "text.json").write_text("{bad")
    (c / "shards" / "shard-00001.json").write_text("[]")
    probs = verify_cache(c, checksum=False)
    assert any(p.startswith("text.json is not valid JSON") for p in probs), probs
    assert any("shard-00001.json" in p and "not a JSON object" in p for p in probs), probs


def test_a_relative_and_an_absolute_weights_path_give_the_same_fingerprint(tmp_path, monkeypatch):
    # `futureduet cache --teacher T` in the run directory, then `train --teacher /abs/T` from the
    # repository: the same teacher, and the cache was refused as stale (fields that differ: teacher).
    from futureduet.targets.build import config_fingerprint

    base = futureduet.get_config("tiny")

    def with_paths(teacher, text=None, codec=None):
        w = dataclasses.replace(base.wrist, teacher=dataclasses.replace(base.wrist.teacher, pretrained_path=teacher))
        return dataclasses.replace(base, wrist=w, text_encoder_path=text,
                                   codec=dataclasses.replace(base.codec, pretrained_path=codec))

    (tmp_path / "T").mkdir()
    monkeypatch.chdir(tmp_path)
    rel, absolute = with_paths("T", "enc", "vae"), with_paths(str(tmp_path / "T"), str(tmp_path / "enc"), str(tmp_path / "vae"))
    assert config_fingerprint(rel) == config_fingerprint(absolute)
    assert config_fingerprint(with_paths("./T/../T", "enc", "vae")) == config_fingerprint(rel)
    # A different directory is a different teacher (or text encoder, or codec): still stale.
    for other in (with_paths("T2", "enc", "vae"), with_paths("T", "enc2", "vae"), with_paths("T", "enc", "vae2")):
        assert config_fingerprint(other) != config_fingerprint(rel)


def test_progress_bar_counts_current_shards_as_done(tiny_dataset, tiny_cache, tmp_path, capsys):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(tiny_cache, out)
    summary = build_cache(futureduet.get_config("tiny"), tiny_dataset, out, episodes_per_shard=2, rank=0, world=1,
                          progress=True)
    n = summary["shards_mine"]
    assert summary["built"] == [] and n >= 2
    assert f"{n}/{n}" in capsys.readouterr().err


def test_two_worker_build_with_progress(tiny_dataset, tiny_cache, tmp_path, capsys):
    # The process-pool path: spawned workers report each shard to the parent's bar through a queue.
    out = tmp_path / "c"
    summary = build_cache(futureduet.get_config("tiny"), tiny_dataset, out, episodes_per_shard=2, workers=2,
                          rank=0, world=1, progress=True)
    n = summary["shards_total"]
    assert sorted(summary["built"]) == [f"shard-{i:05d}" for i in range(n)]
    assert f"{n}/{n}" in capsys.readouterr().err
    assert verify_cache(out) == []
    assert sorted(_files(out)) == sorted(_files(tiny_cache))
