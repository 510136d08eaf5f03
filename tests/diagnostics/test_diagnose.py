"""The diagnostics on a real (random-weight) tiny model and a real mw-quick demo dataset."""

import json
import math
import shutil

import numpy as np
import torch

from futureduet.cli import main as cli
from futureduet.configs import get_config
from futureduet.diagnostics.intervention import kv_sensitivity
from futureduet.diagnostics.queries import QuerySource, select_queries
from futureduet.diagnostics.regions import TokenGrid, query_regions
from futureduet.policy.testing import make_tiny_checkpoint


def test_kv_sensitivity_is_matched_and_measures_a_real_change():
    torch.manual_seed(0)
    cfg = get_config("tiny")
    model = cfg.create_model().eval()
    obs = cfg.fake_observation(1)
    grid = TokenGrid.from_config(cfg)
    obj = np.zeros((64, 64))
    obj[16:40, 16:40] = 1
    robot = np.zeros((64, 64))
    robot[:, 56:] = 1
    regions = query_regions(grid, obj, robot, 0.2)
    noise = torch.randn(1, cfg.horizon, cfg.action_dim)
    runs = [kv_sensitivity(model, obs, noise, regions, draws=2, rng=np.random.default_rng(3),
                           layers=None, num_steps=2) for _ in range(2)]
    assert runs[0] == runs[1]  # same noise and background draws: identical numbers
    r = runs[0]
    assert r["d_O"] > 0 and r["d_G"] > 0 and r["d_BO"] > 0
    assert math.isfinite(r["R_O"]) and math.isfinite(r["R_G"])


def test_queries_are_matched_and_show_the_object(quick_demos):
    data, _ = quick_demos
    a, b = select_queries(data, 5, seed=1), select_queries(data, 5, seed=1)
    assert a == b and len(a) == 5
    assert len({q.task for q in a}) == 4  # round robin over the four mw-quick tasks
    src = QuerySource(data)
    for q in a:
        image, obj, robot = src.oracle(q)
        assert obj.sum() >= 4 and robot.max() > 0 and image.shape[:2] == obj.shape


def test_diagnose_cli_compares_checkpoints_on_the_same_queries(quick_demos, tmp_path, capsys):
    data, _ = quick_demos
    ckpts = [make_tiny_checkpoint(tmp_path / f"ck{s}", "tiny", seed=s) for s in (0, 1)]
    out = tmp_path / "diag"
    rc = cli(["diagnose", "readout", "--checkpoint", str(ckpts[0]), "--checkpoint", str(ckpts[1]),
              "--label", "a", "--label", "b", "--data", str(data), "--out", str(out), "--queries", "3",
              "--draws", "1", "--steps", "2", "--heatmaps", "2", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    res = json.loads((out / "diagnostics.json").read_text())
    assert list(res["checkpoints"]) == ["a", "b"] and len(res["queries"]) == 3
    rows = {lab: res["checkpoints"][lab]["per_query"] for lab in ("a", "b")}
    assert [(r["episode"], r["frame"]) for r in rows["a"]] == [(r["episode"], r["frame"]) for r in rows["b"]]
    for r in rows["a"]:
        assert r["robot_tokens"] > 0 and math.isfinite(r["RR_G"]) and math.isfinite(r["R_G"])
    assert res["checkpoints"]["a"]["summary"]["all"]["RR_G"]["n"] == 3
    # Different weights read differently.
    assert rows["a"][0]["RR_G"] != rows["b"][0]["RR_G"]
    md = (out / "diagnostics.md").read_text()
    assert "| a |" in md and "Change against `a`" in md
    assert res["reference"] == "a" and set(res["changes"]) == {"b"}
    ch = res["changes"]["b"]["RR_G"]
    want = sum(x["RR_G"] - y["RR_G"] for x, y in zip(rows["b"], rows["a"])) / 3
    assert ch["n"] == 3 and math.isclose(ch["mean"], want) and ch["ci95"][0] <= ch["mean"] <= ch["ci95"][1]
    for name in ("metrics.png", "heatmaps.png"):
        assert (out / name).stat().st_size > 1000


def test_diagnose_errors_name_what_is_wrong(quick_demos, tmp_path, capsys):
    data, _ = quick_demos
    bimanual = make_tiny_checkpoint(tmp_path / "ckb", "tiny-bimanual")
    rc = cli(["diagnose", "readout", "--checkpoint", str(bimanual), "--data", str(data), "--out",
              str(tmp_path / "o"), "--queries", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "observation.images.wrist_left" in err
    rc = cli(["diagnose", "readout", "--checkpoint", str(bimanual), "--data", str(tmp_path), "--out",
              str(tmp_path / "o"), "--queries", "1", "--no-progress"])
    assert rc == 2 and "not a LeRobot dataset" in capsys.readouterr().err
    bare = tmp_path / "no_oracle"
    shutil.copytree(data, bare, ignore=shutil.ignore_patterns("oracle", "staging"))
    rc = cli(["diagnose", "readout", "--checkpoint", str(bimanual), "--data", str(bare), "--out",
              str(tmp_path / "o"), "--queries", "1", "--no-progress"])
    assert rc == 2 and "oracle/index.json not found" in capsys.readouterr().err


def test_paired_change_sees_a_small_shift_that_the_query_spread_hides():
    from futureduet.diagnostics.run import paired_change, summarize

    rng = np.random.default_rng(0)
    base = rng.uniform(0.5, 3.0, size=200)  # queries differ a lot; each checkpoint reads them alike
    shift = 0.05 + rng.normal(0, 0.05, size=200)
    ref = [{"RR_O": float(x)} for x in base]
    new = [{"RR_O": float(x + d)} for x, d in zip(base, shift)]
    new[7]["RR_O"] = float("nan")  # a query with no object tokens in one model: dropped from the pair
    c = paired_change(new, ref, "RR_O")
    assert c["n"] == 199 and c["separated"] and 0.03 < c["ci95"][0] < 0.05 < c["ci95"][1] < 0.07
    # Two unpaired means with their standard errors would not separate the same shift.
    a, b = summarize([r["RR_O"] for r in new]), summarize([r["RR_O"] for r in ref])
    assert abs(a["mean"] - b["mean"]) < 1.96 * math.hypot(a["sem"], b["sem"])
    assert paired_change([{"RR_O": float("nan")}], [{"RR_O": 1.0}], "RR_O")["n"] == 0
