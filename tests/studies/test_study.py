"""The study runner: arms differ only in their switches; a tiny study runs end to end and resumes."""

import dataclasses
import json

import pytest

from futureduet.cli import main as cli
from futureduet.studies.runner import Study, StudyConfig
from futureduet.studies.specs import STUDIES


@pytest.mark.parametrize("study", sorted(STUDIES))
def test_arms_differ_only_in_the_study_switches(study):
    spec = STUDIES[study]
    cfgs = [a.config("tiny") for a in spec.arms]
    strip = lambda c: dataclasses.replace(
        c, name="", main_targets=(), wrist=dataclasses.replace(c.wrist, pathway="", target="", encoder=""))
    assert all(strip(c) == strip(cfgs[0]) for c in cfgs)
    switches = {(c.wrist.pathway, c.wrist.target, c.wrist.encoder, c.main_targets) for c in cfgs}
    assert len(switches) == len(cfgs)  # no two arms are the same model
    if study == "wrist":
        assert all(c.main_targets == ("rgb",) for c in cfgs)  # RGB-only main view throughout


def test_plan_lists_every_training_and_shares_caches(tmp_path):
    s = Study(StudyConfig(study="factorial", out=str(tmp_path), seeds=(0, 1, 2), dry_run=True))
    plan = s.plan()
    assert plan["trainings"] == 8 * 3 and plan["teacher"]
    caches = {a["name"]: a["cache"] for a in plan["arms"]}
    # The cache depends on the cached targets, not on model switches such as the loss set.
    assert caches["unified-rgb"] != caches["separate-rgb"]
    assert len(set(caches.values())) == 8  # each arm caches a different target set


def test_tiny_study_runs_end_to_end_and_resumes(quick_demos, tmp_path, capsys):
    data, _ = quick_demos
    out = tmp_path / "study"
    args = ["study", "run", "wrist", "--out", str(out), "--data", str(data), "--tasks", "drawer-close",
            "--arms", "main-only,separate", "--train-steps", "2", "--batch-size", "2", "--eval-episodes", "1",
            "--readout-queries", "2", "--no-progress"]
    assert cli(args) == 0, capsys.readouterr().err
    res = json.loads((out / "study.json").read_text())
    assert [r["arm"] for r in res["runs"]] == ["main-only", "separate"]
    for r in res["runs"]:
        assert 0.0 <= r["mean_success"] <= 1.0 and r["infer_ms"] > 0 and r["deployed_params"] > 0
        ev = json.loads((out / "arms" / r["arm"] / "seed_0" / "eval" / "results.json").read_text())
        assert ev["tasks"]["drawer-close"]["episodes"] == 1
    # The separate pathway adds the wrist encoder and adapters to the deployed model.
    s = res["summary"]
    assert s["separate"]["deployed_params"] > s["main-only"]["deployed_params"]
    assert "| `separate` |" in (out / "study.md").read_text() and (out / "study.png").stat().st_size > 1000
    readout = json.loads((out / "readout" / "diagnostics.json").read_text())
    assert list(readout["checkpoints"]) == ["main-only", "separate"] and len(readout["queries"]) == 2
    model = out / "arms" / "separate" / "seed_0" / "run" / "deployed" / "model.safetensors"
    stamp = model.stat().st_mtime_ns
    assert cli(args) == 0  # re-running resumes: nothing is retrained
    assert model.stat().st_mtime_ns == stamp


def test_bad_study_input_is_named(tmp_path, capsys):
    assert cli(["study", "run", "wrst", "--out", str(tmp_path), "--dry-run"]) == 2
    assert "studies: ['factorial', 'wrist']" in capsys.readouterr().err
    assert cli(["study", "run", "wrist", "--arms", "nope", "--out", str(tmp_path), "--dry-run"]) == 2
    assert "has no arm 'nope'" in capsys.readouterr().err
