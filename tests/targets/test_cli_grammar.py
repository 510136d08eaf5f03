"""One command-line grammar: every command that takes a model config spells it `--config NAME`
plus `--model.<field> VALUE` (configs/overrides.py), refuses the removed `--set a.b=V` with the new
spelling, and answers a typo with tyro's "Perhaps you meant"."""

import json
from pathlib import Path

import fake_lerobot as fl
import numpy as np
import pytest

from futureduet.configs import cli as configs_cli
from futureduet.configs.overrides import load_config, parse_command
from futureduet.data import cli as data_cli
from futureduet.targets import cli as cache_cli
from futureduet.targets import teacher_cli

SRC = Path(__file__).resolve().parents[2] / "src" / "futureduet"
SWITCH = ["--model.wrist.pathway", "unified", "--model.wrist.target", "rgb"]


def _run(words):
    group, rest = words[0], words[1:]
    if group == "data":
        return data_cli.main(rest)
    if group == "cache":
        return cache_cli.main(rest)
    if group == "teacher":
        return teacher_cli.main(rest)
    return configs_cli.main(rest)


COMMANDS = {  # each command with its required words; the switch and --set are appended
    "data stats": ["data", "stats", "DS"],
    "cache": ["cache", "--config", "tiny", "--data", "DS", "--out", "C"],
    "cache verify": ["cache", "verify", "C", "--config", "tiny"],
    "cache show": ["cache", "show", "C", "--episode", "0", "--out", "x.png", "--config", "tiny"],
    "teacher pretrain": ["teacher", "pretrain", "--data", "DS", "--out", "T"],
    "configs show": ["configs", "show", "tiny"],
}


@pytest.mark.parametrize("name", list(COMMANDS))
def test_set_is_refused_with_the_new_spelling(name, capsys):
    assert _run(COMMANDS[name] + ["--set", "wrist.pathway=unified"]) == 2
    err = capsys.readouterr().err
    assert "--set was removed" in err and "`--model.wrist.pathway unified`" in err, err


@pytest.mark.parametrize("name", list(COMMANDS))
def test_a_typo_gets_did_you_mean(name, capsys):
    with pytest.raises(SystemExit) as e:
        _run(COMMANDS[name] + ["--model.wrist.pathwy", "unified"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Perhaps you meant" in err and "--model.wrist.pathway" in err


@pytest.mark.parametrize("name", list(COMMANDS))
def test_the_old_configs_spelling_points_at_the_common_one(name, capsys):
    with pytest.raises(SystemExit):
        _run(COMMANDS[name] + ["--wrist.pathway", "unified"])
    assert "--model.wrist.pathway" in capsys.readouterr().err


def test_train_refuses_set_too(capsys):
    from futureduet.training import cli as train_cli

    assert train_cli.main(["--config", "tiny", "--out", "RUN", "--set", "wrist.pathway=unified"]) == 2
    assert "`--model.wrist.pathway unified`" in capsys.readouterr().err


@pytest.mark.parametrize(("words", "hint"), [(["cache", "verfy", "C"], "'verify'"), (["data", "stat", "D"], "'stats'"),
                                             (["teacher", "pretrian"], "'pretrain'")])
def test_a_misspelt_verb_gets_did_you_mean(words, hint, capsys):
    assert _run(words) == 2
    assert f"Did you mean {hint}" in capsys.readouterr().err


def test_model_words_without_config_are_refused(tiny_cache, capsys):
    assert cache_cli.main(["verify", str(tiny_cache), *SWITCH]) == 2
    assert "need --config NAME" in capsys.readouterr().err


def test_every_command_spells_the_switch_the_same(tmp_path, capsys):
    assert configs_cli.main(["show", "tiny", *SWITCH]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["wrist"]["pathway"], shown["wrist"]["target"]) == ("unified", "rgb")
    assert configs_cli.main(["show", "--config", "tiny", *SWITCH]) == 0
    assert json.loads(capsys.readouterr().out) == shown
    parsed = [parse_command(cls, words + SWITCH, prog="t") for cls, words in (
        (data_cli.StatsArgs, ["DS"]), (cache_cli.BuildArgs, ["--config", "tiny", "--data", "D", "--out", "C"]),
        (cache_cli.VerifyArgs, ["C", "--config", "tiny"]), (teacher_cli.PretrainArgs, ["--data", "D", "--out", "T"]))]
    assert all(json.loads(json.dumps(p.model.to_dict())) == shown for p in parsed)


def test_teacher_and_repeated_data(tmp_path):
    a = parse_command(teacher_cli.PretrainArgs, ["--data", "A", "--data", "B", "--out", "T"], prog="t")
    assert a.data == ("A", "B")
    b = parse_command(cache_cli.BuildArgs, ["--config", "tiny", "--data", "D", "--out", "C", "--teacher", "TD"],
                      prog="t")
    assert b.model.wrist.teacher.pretrained_path == "TD"


def test_teacher_pretrain_without_data_says_so(tmp_path, capsys):
    assert teacher_cli.main(["pretrain", "--out", str(tmp_path / "T")]) == 2
    assert "--data is required" in capsys.readouterr().err
    assert not (tmp_path / "T").exists()


def test_teacher_settings_reach_the_pipeline_and_the_cli():
    from futureduet import pipeline as pl

    a = parse_command(teacher_cli.PretrainArgs, ["--data", "D", "--out", "T", "--steps", "7", "--mask-ratio", "0.3"],
                      prog="t")
    cfg = pl.TeacherConfig(model=a.model, data=("D",), out="T", steps=7, mask_ratio=0.3)
    assert (a.steps, a.mask_ratio, a.lr) == (cfg.steps, cfg.mask_ratio, cfg.lr) == (7, 0.3, 1e-3)


def test_config_file_and_bad_names(tmp_path, capsys):
    cfg = load_config("tiny")
    (tmp_path / "config.json").write_text(json.dumps(cfg.to_dict()))
    assert load_config(str(tmp_path)) == cfg and load_config(str(tmp_path / "config.json")) == cfg
    assert configs_cli.main(["show", "tiyn"]) == 2
    assert "did you mean" in capsys.readouterr().err.lower()
    assert configs_cli.main(["show", str(tmp_path / "missing.json")]) == 2
    assert "not found" in capsys.readouterr().err


def test_cache_verify_sees_the_override(tiny_dataset, tiny_cache, capsys):
    assert cache_cli.main(["verify", str(tiny_cache), "--config", "tiny", "--data", str(tiny_dataset),
                           "--no-checksum"]) == 0
    capsys.readouterr()
    assert cache_cli.main(["verify", str(tiny_cache), "--config", "tiny", *SWITCH, "--no-checksum"]) == 1
    assert "'pathway'" in capsys.readouterr().err


def test_no_module_advises_set():
    hits = [p.relative_to(SRC).as_posix() for p in SRC.rglob("*.py")
            if p.name != "overrides.py" and ("--set " in p.read_text() or '"--set"' in p.read_text())]
    assert hits == []


def test_show_writes_overlays(tiny_cache, tmp_path):
    from PIL import Image

    out = tmp_path / "ep1.png"
    assert cache_cli.main(["show", str(tiny_cache), "--episode", "1", "--config", "tiny", "--out", str(out),
                           "--rows", "3"]) == 0
    img = np.asarray(Image.open(out))
    # 3 rows of 96 px; columns: main, masks, skeleton, wrist, decoded context + future latent
    assert img.shape[0] == 3 * 96 and img.shape[1] == 6 * 96
    meta = json.loads((tiny_cache / "cache.json").read_text())
    assert cache_cli.main(["show", meta["dataset"], "--episode", "7", "--out", str(out)]) == 2  # no such episode


def test_stats_without_config_uses_the_lerobot_names(tmp_path, capsys):
    fl.write_dataset(tmp_path / "ds", lengths=(6, 5))
    assert data_cli.main(["stats", str(tmp_path / "ds")]) == 0
    assert "action" in capsys.readouterr().out


def test_bench_train_takes_the_same_words(capsys):
    from futureduet.bench import train_bench
    from futureduet.configs.overrides import split_model_words

    words = ["--config", "tiny", "--out", "X", *SWITCH, "--model.main-targets", "rgb", "mask", "--steps", "2"]
    assert split_model_words(words, "t") == (
        [*SWITCH, "--model.main-targets", "rgb", "mask"], ["--config", "tiny", "--out", "X", "--steps", "2"])
    assert train_bench.main(["--config", "tiny", "--out", "X", "--set", "wrist.pathway=unified"]) == 2
    assert "`--model.wrist.pathway unified`" in capsys.readouterr().err


def test_bench_latency_config_and_deprecated_preset(tmp_path, capsys):
    from futureduet.bench.latency import main

    fast = ["--runs", "1", "--warmup", "0", "--steps", "1", "--no-probe"]
    assert main(["--config", "tiny-bimanual", "--out", str(tmp_path / "a.json"), *fast]) == 0
    assert "deprecated" not in capsys.readouterr().err
    assert main(["--preset", "tiny-bimanual", "--out", str(tmp_path / "b.json"), *fast]) == 0
    assert "--preset is deprecated, use --config" in capsys.readouterr().err
    a, b = (json.loads((tmp_path / f"{n}.json").read_text()) for n in "ab")
    assert a["preset"] == b["preset"] == "tiny-bimanual"


def test_no_progress_is_accepted_by_cache_and_teacher():
    b = parse_command(cache_cli.BuildArgs, ["--config", "tiny", "--data", "D", "--out", "C", "--no-progress"], prog="t")
    a = parse_command(teacher_cli.PretrainArgs, ["--data", "D", "--out", "T", "--no-progress"], prog="t")
    assert (b.progress, a.progress) == (False, False)
    assert parse_command(teacher_cli.PretrainArgs, ["--data", "D", "--out", "T"], prog="t").progress
