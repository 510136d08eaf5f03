"""`futureduet eval compare`: pooled Wilson cells, seed spread, Newcombe differences, refusals."""

import json

import pytest

from futureduet.eval.cli import main
from futureduet.eval.compare import CompareError, compare, newcombe_diff


def _results(d, successes: dict[str, list[bool]], seeds=None):
    d.mkdir(parents=True)
    tasks = {t: {"success": sum(v) / len(v), "successes": sum(v), "episodes": len(v)} for t, v in successes.items()}
    seeds = seeds or {t: list(range(1000000, 1000000 + len(v))) for t, v in successes.items()}
    r = {"suite": "mw-quick", "setting": "clean", "tasks": tasks, "task_seeds": seeds,
         "mean_success": sum(v["success"] for v in tasks.values()) / len(tasks)}
    (d / "results.json").write_text(json.dumps(r))


def test_newcombe_matches_the_published_example():
    # Newcombe (1998), Stat. Med. 17:873, example (a): 56/70 vs 48/80 -> 0.2000 [0.0524, 0.3339].
    d, lo, hi = newcombe_diff(56, 70, 48, 80)
    assert d == pytest.approx(0.2) and lo == pytest.approx(0.0524, abs=1e-4) and hi == pytest.approx(0.3339, abs=1e-4)


def test_pooled_cells_seed_spread_and_separation(tmp_path):
    _results(tmp_path / "a0", {"push": [True] * 9 + [False], "drawer": [True] * 10})
    _results(tmp_path / "a1", {"push": [True] * 7 + [False] * 3, "drawer": [True] * 10})
    _results(tmp_path / "b0", {"push": [False] * 10, "drawer": [True] * 2 + [False] * 8})
    c = compare([("a", str(tmp_path / "a*")), ("b", str(tmp_path / "b0"))])
    push = c["models"]["a"]["tasks"]["push"]
    assert (push["successes"], push["episodes"]) == (16, 20) and push["seed_sd"] == pytest.approx(0.1414, abs=1e-4)
    assert c["models"]["b"]["tasks"]["push"]["seed_sd"] is None  # one seed: no spread to report
    d = c["differences"]["a - b"]
    assert d["mean_diff"] == pytest.approx(((0.8 - 0.0) + (1.0 - 0.2)) / 2) and d["separated"]


def test_different_episodes_are_refused(tmp_path):
    _results(tmp_path / "a", {"push": [True, False]})
    _results(tmp_path / "b", {"push": [True, False]}, seeds={"push": [5, 6]})
    with pytest.raises(CompareError, match="seeds-from"):
        compare([("a", str(tmp_path / "a")), ("b", str(tmp_path / "b"))])


def test_cli_writes_table_plot_and_json(tmp_path, capsys):
    _results(tmp_path / "a", {"push": [True, False]})
    _results(tmp_path / "b", {"push": [False, False]})
    out = tmp_path / "cmp"
    assert main(["compare", "--model", f"a={tmp_path / 'a'}", "--model", f"b={tmp_path / 'b'}", "--out", str(out)]) == 0
    assert {p.name for p in out.iterdir()} == {"compare.json", "compare.md", "compare.png"}
    assert "1/2" in (out / "compare.md").read_text()
    assert main(["compare", "--model", f"a={tmp_path / 'nothing*'}", "--out", str(out)]) == 2
    assert "matches no eval sim output" in capsys.readouterr().err
