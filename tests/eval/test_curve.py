"""`futureduet eval curve`: pooled points in budget order, seed spread, target verdict, refusals."""

import json

import pytest

from futureduet.eval.cli import main
from futureduet.eval.compare import CompareError
from futureduet.eval.curve import curve, markdown
from futureduet.eval.stats import wilson_interval


def _results(d, successes: dict[str, list[bool]], suite="mw-quick"):
    d.mkdir(parents=True)
    tasks = {t: {"success": sum(v) / len(v), "successes": sum(v), "episodes": len(v)} for t, v in successes.items()}
    r = {"suite": suite, "setting": "clean", "tasks": tasks,
         "task_seeds": {t: list(range(1000000, 1000000 + len(v))) for t, v in successes.items()},
         "mean_success": sum(v["success"] for v in tasks.values()) / len(tasks)}
    (d / "results.json").write_text(json.dumps(r))


def test_points_are_sorted_pooled_and_carry_the_seed_spread(tmp_path):
    _results(tmp_path / "s2000_0", {"push": [True] * 3 + [False] * 7, "drawer": [True] * 10})
    _results(tmp_path / "s2000_1", {"push": [True] * 1 + [False] * 9, "drawer": [True] * 8 + [False] * 2})
    _results(tmp_path / "s600_0", {"push": [False] * 5, "drawer": [True] * 2 + [False] * 3})  # fewer episodes: allowed
    c = curve([(2000.0, str(tmp_path / "s2000_*")), (600.0, str(tmp_path / "s600_0"))], "steps", target=0.9)
    assert [p["x"] for p in c["points"]] == [600.0, 2000.0]
    p = c["points"][1]
    assert p["pooled"]["successes"] == 22 and p["pooled"]["episodes"] == 40
    assert p["pooled"]["ci95"] == pytest.approx(list(wilson_interval(22, 40)))
    assert p["seed_means"] == [0.65, 0.45] and p["seed_sd"] == pytest.approx(0.1414, abs=1e-4)
    assert p["tasks"]["push"]["successes"] == 4 and c["points"][0]["seed_sd"] is None
    text = markdown(c)
    assert "| 2000 | 2 | 0.550 ± 0.14 |" in text and "4/20" in text
    assert "Target 0.90: not reached" in text  # 22/40: upper end ~0.69


def test_the_cli_writes_json_markdown_and_plot_and_refuses_mixed_suites(tmp_path, capsys):
    _results(tmp_path / "a", {"push": [True, False]})
    _results(tmp_path / "b", {"push": [True, True]})
    out = tmp_path / "curve"
    assert main(["curve", "--point", f"1={tmp_path / 'a'}", "--point", f"2={tmp_path / 'b'}", "--out", str(out)]) == 0
    assert json.loads((out / "curve.json").read_text())["points"][1]["mean_success"] == 1.0
    assert (out / "curve.png").stat().st_size > 1000 and "success against budget" in (out / "curve.md").read_text()
    _results(tmp_path / "c", {"push": [True, False]}, suite="mw10")
    with pytest.raises(CompareError, match="different suites"):
        curve([(1.0, str(tmp_path / "a")), (2.0, str(tmp_path / "c"))])
    with pytest.raises(CompareError, match="share one budget"):
        curve([(1.0, str(tmp_path / "a")), (1.0, str(tmp_path / "b"))])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "results.json").write_text("{not json")
    assert main(["curve", "--point", f"1={tmp_path / 'bad'}", "--out", str(out)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["curve", "--point", "many=glob", "--out", str(out)])
    assert "expected [MODEL:]X=GLOB with a number X" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["curve", "--point", f":1={tmp_path / 'a'}", "--out", str(out)])  # an empty model name
    assert "expected [MODEL:]X=GLOB" in capsys.readouterr().err


def test_a_point_can_be_one_model_of_a_compare_output(tmp_path):
    """A published `eval compare` result whose runs are gone still makes a point, with the same
    pooled row as the runs would give."""
    from futureduet.eval.compare import compare

    for i, k in enumerate((3, 1)):
        _results(tmp_path / f"m_{i}", {"push": [True] * k + [False] * (10 - k), "drawer": [True] * (9 - i) + [False] * (1 + i)})
    _results(tmp_path / "late_0", {"push": [True] * 5 + [False] * 5, "drawer": [True] * 10})
    (tmp_path / "cmp").mkdir()
    (tmp_path / "cmp" / "compare.json").write_text(json.dumps(compare([("ours", str(tmp_path / "m_*"))])))
    from_runs = curve([(10.0, str(tmp_path / "m_*"))])["points"][0]
    c = curve([(20.0, str(tmp_path / "late_0")), (10.0, f"{tmp_path / 'cmp'}#ours")], "demos per task")
    assert [p["x"] for p in c["points"]] == [10.0, 20.0]
    assert c["points"][0] == from_runs and c["points"][0]["pooled"]["successes"] == 21
    assert "| 10 | 2 | 0.525 ± 0.11 |" in markdown(c)  # seeds 0.60 and 0.45
    with pytest.raises(CompareError, match="has no model 'theirs'"):
        curve([(10.0, f"{tmp_path / 'cmp' / 'compare.json'}#theirs")])
    with pytest.raises(CompareError, match="is not a file"):
        curve([(10.0, f"{tmp_path / 'nowhere.json'}#ours")])
    _results(tmp_path / "other", {"push": [True]}, suite="mw10")
    with pytest.raises(CompareError, match="different suites"):
        curve([(1.0, str(tmp_path / "other")), (10.0, f"{tmp_path / 'cmp'}#ours")])
    (tmp_path / "cmp" / "compare.json").write_text(json.dumps({"suite": "mw-quick", "setting": "clean", "tasks": []}))
    with pytest.raises(CompareError, match="not an `eval compare` output"):
        curve([(10.0, f"{tmp_path / 'cmp'}#ours")])


def test_named_models_are_series_on_one_curve(tmp_path, capsys):
    for name, ks in (("fd", (2, 8)), ("fw", (1, 5))):
        for x, k in zip((2000, 8000), ks):
            _results(tmp_path / f"{name}{x}_0", {"push": [True] * k + [False] * (10 - k)})
    out = tmp_path / "curve"
    argv = ["curve", "--out", str(out), "--target", "0.9"]
    for name in ("fw", "fd"):  # series keep the order first named; points sort by budget within one
        argv += ["--point", f"{name}:8000={tmp_path / f'{name}8000_0'}", "--point", f"{name}:2000={tmp_path / f'{name}2000_0'}"]
    assert main(argv) == 0
    c = json.loads((out / "curve.json").read_text())
    assert c["models"] == ["fw", "fd"]
    assert [(p["model"], p["x"], p["pooled"]["successes"]) for p in c["points"]] == [
        ("fw", 2000.0, 1), ("fw", 8000.0, 5), ("fd", 2000.0, 2), ("fd", 8000.0, 8)]
    text = (out / "curve.md").read_text()
    assert "| fd | 8000 | 1 | 0.800 |" in text
    assert "Target 0.90 (fw): not reached" in text and "Target 0.90 (fd): not excluded" in text  # 8/10: upper end ~0.94
    assert (out / "curve.png").stat().st_size > 1000
    with pytest.raises(CompareError, match="share one budget"):
        curve([("fd", 1.0, str(tmp_path / "fd2000_0")), ("fd", 1.0, str(tmp_path / "fd8000_0"))])
    # the same budget for two models is two points, not a clash
    assert len(curve([("fd", 1.0, str(tmp_path / "fd2000_0")), ("fw", 1.0, str(tmp_path / "fw2000_0"))])["points"]) == 2
    with pytest.raises(CompareError, match="of every --point"):
        curve([("fd", 1.0, str(tmp_path / "fd2000_0")), ("", 2.0, str(tmp_path / "fw2000_0"))])
