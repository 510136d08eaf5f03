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


def test_the_plot_marks_each_training_seed_on_its_models_mean_bar(tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PathCollection

    from futureduet.eval.compare import figure

    _results(tmp_path / "a0", {"push": [True] * 9 + [False], "drawer": [True] * 10})
    _results(tmp_path / "a1", {"push": [True] * 7 + [False] * 3, "drawer": [True] * 10})
    _results(tmp_path / "b0", {"push": [False] * 10, "drawer": [True] * 2 + [False] * 8})
    c = compare([("a", str(tmp_path / "a*")), ("b", str(tmp_path / "b0"))])
    fig = figure(c)
    dots = [col.get_offsets() for col in fig.axes[0].collections if isinstance(col, PathCollection)]
    plt.close(fig)
    assert len(dots) == 1  # model a has two seeds; b has one, so no dots for it
    assert sorted(dots[0][:, 1]) == pytest.approx(sorted(c["models"]["a"]["seed_means"]))
    assert sorted(dots[0][:, 1]) == pytest.approx([0.85, 0.95])
    bar_x = fig.axes[0].patches[len(c["tasks"])].get_x() + fig.axes[0].patches[len(c["tasks"])].get_width() / 2
    assert list(dots[0][:, 0]) == pytest.approx([bar_x, bar_x])  # on model a's "mean" bar
    # the one-seed model first: the dots' legend entry still appears, once
    fig = figure(compare([("b", str(tmp_path / "b0")), ("a", str(tmp_path / "a*"))]))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    plt.close(fig)
    assert labels.count("one training seed's mean") == 1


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


def test_summary_reads_each_comparison_and_refuses_mixed_pairs(tmp_path, capsys):
    # Two cells of the same pair: the summary repeats each compare.json's numbers, no recomputing.
    for cell, (ka, kb) in {"one": (9, 1), "two": (5, 5)}.items():
        _results(tmp_path / cell / "a", {"push": [True] * ka + [False] * (10 - ka)})
        _results(tmp_path / cell / "b", {"push": [True] * kb + [False] * (10 - kb)})
        assert main(["compare", "--model", f"a={tmp_path / cell / 'a'}", "--model", f"b={tmp_path / cell / 'b'}",
                     "--out", str(tmp_path / cell / "cmp")]) == 0
    out = tmp_path / "sum"
    assert main(["summary", "--cell", f"one={tmp_path / 'one' / 'cmp'}",
                 "--cell", f"two={tmp_path / 'two' / 'cmp' / 'compare.json'}", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    one = json.loads((tmp_path / "one" / "cmp" / "compare.json").read_text())["differences"]["a - b"]
    assert s["pair"] == "a - b" and [r["cell"] for r in s["cells"]] == ["one", "two"]
    assert s["cells"][0]["ci95"] == one["ci95"] and s["cells"][0]["separated"] and not s["cells"][1]["separated"]
    md = (out / "summary.md").read_text()
    assert "| two | 1 | 1 |" in md and "+0.000 [" in md and "above b in 1 of 2 cells" in md
    assert (out / "summary.png").stat().st_size > 0
    # A cell of another pair, a three-model comparison and a missing file are refused by name.
    _results(tmp_path / "c", {"push": [True] * 3 + [False] * 7})
    assert main(["compare", "--model", f"c={tmp_path / 'c'}", "--model", f"b={tmp_path / 'one' / 'b'}",
                 "--out", str(tmp_path / "other")]) == 0
    capsys.readouterr()
    assert main(["summary", "--cell", f"one={tmp_path / 'one' / 'cmp'}", "--cell", f"x={tmp_path / 'other'}",
                 "--out", str(out)]) == 2
    assert "different model pairs (a - b, c - b)" in capsys.readouterr().err
    assert main(["summary", "--cell", f"none={tmp_path / 'nowhere'}", "--out", str(out)]) == 2
    assert "--cell none" in capsys.readouterr().err
    assert main(["compare", "--model", f"a={tmp_path / 'one' / 'a'}", "--model", f"b={tmp_path / 'one' / 'b'}",
                 "--model", f"c={tmp_path / 'c'}", "--out", str(tmp_path / "three")]) == 0
    capsys.readouterr()
    assert main(["summary", "--cell", f"three={tmp_path / 'three'}", "--out", str(out)]) == 2
    assert "compares 3 models" in capsys.readouterr().err


def test_a_model_of_an_earlier_comparison_is_compared_on_its_pooled_row(tmp_path):
    # A committed compare.json can stand for a model whose run directories are gone.
    _results(tmp_path / "a0", {"push": [True] * 9 + [False], "drawer": [True] * 10})
    _results(tmp_path / "a1", {"push": [True] * 7 + [False] * 3, "drawer": [True] * 10})
    _results(tmp_path / "b0", {"push": [False] * 10, "drawer": [True] * 2 + [False] * 8})
    first = compare([("a", str(tmp_path / "a*")), ("b", str(tmp_path / "b0"))])
    assert first["task_seeds"]["push"] == list(range(1000000, 1000010))
    (tmp_path / "c1").mkdir()
    (tmp_path / "c1" / "compare.json").write_text(json.dumps(first))
    again = compare([("b", str(tmp_path / "b0")), ("a", f"{tmp_path / 'c1'}#a")])
    assert again["models"]["a"] == first["models"]["a"] and again["seeds_not_recorded"] == []
    assert again["differences"]["b - a"]["mean_diff"] == pytest.approx(-first["differences"]["a - b"]["mean_diff"])
    # Other seeds than the runs it meets: refused, as for run directories.
    _results(tmp_path / "x0", {"push": [True] * 10, "drawer": [True] * 10},
             seeds={"push": list(range(10)), "drawer": list(range(10))})
    with pytest.raises(CompareError, match="seeds-from"):
        compare([("x", str(tmp_path / "x0")), ("a", f"{tmp_path / 'c1'}#a")])
    # An older compare.json without its seeds: matched on episode counts, and flagged.
    old = {k: v for k, v in first.items() if k not in ("task_seeds", "seeds_not_recorded")}
    (tmp_path / "c0.json").write_text(json.dumps(old))
    loose = compare([("b", str(tmp_path / "b0")), ("a", f"{tmp_path / 'c0.json'}#a")])
    assert loose["seeds_not_recorded"] == ["a"]
    assert loose["differences"]["b - a"]["mean_diff"] == again["differences"]["b - a"]["mean_diff"]
    from futureduet.eval.compare import markdown

    assert "not seed by seed" in markdown(loose)
    _results(tmp_path / "y0", {"push": [True] * 5, "drawer": [True] * 5})  # 5 episodes per task, not 10
    with pytest.raises(CompareError, match="seeds-from"):
        compare([("y", str(tmp_path / "y0")), ("a", f"{tmp_path / 'c0.json'}#a")])
    with pytest.raises(CompareError, match="has no model 'z'"):
        compare([("b", str(tmp_path / "b0")), ("z", f"{tmp_path / 'c1'}#z")])
    with pytest.raises(CompareError, match="records its evaluation seeds"):
        compare([("a", f"{tmp_path / 'c0.json'}#a")])


def test_over_seeds_is_welchs_t_interval_on_the_seed_means(tmp_path):
    from futureduet.eval.compare import welch_seed_diff

    # Equal n and variances: Welch's df is 2n - 2 = 2, t(0.975, 2) = 4.3027 (tables); se = sqrt(1 + 1).
    w = welch_seed_diff([1.0, 3.0], [0.0, 2.0])
    assert w["mean_diff"] == 1.0 and w["df"] == pytest.approx(2.0) and not w["separated"]
    assert w["ci95"] == pytest.approx([1 - 4.3027 * 2**0.5, 1 + 4.3027 * 2**0.5], abs=1e-3)
    assert welch_seed_diff([0.5], [0.1, 0.2]) is None  # one seed: no spread to test against
    flat = welch_seed_diff([0.5, 0.5], [0.1, 0.1])
    assert flat["ci95"] is None and not flat["separated"]
    # In a comparison: separated over episodes (many episodes per seed) yet not over 2 seeds apart.
    for name, ks in {"a": (9, 5), "b": (2, 3)}.items():
        for i, k in enumerate(ks):
            _results(tmp_path / f"{name}{i}", {"push": [True] * k + [False] * (10 - k)})
    assert main(["compare", "--model", f"a={tmp_path / 'a*'}", "--model", f"b={tmp_path / 'b*'}",
                 "--out", str(tmp_path / "cmp")]) == 0
    c = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    d = c["differences"]["a - b"]
    assert d["separated"] and not d["over_seeds"]["separated"]
    assert d["over_seeds"]["ci95"] == pytest.approx(welch_seed_diff([0.9, 0.5], [0.2, 0.3])["ci95"])
    assert "Over training seeds (2 and 2): +0.450" in (tmp_path / "cmp" / "compare.md").read_text()
    # Planning figures beside the intervals: seeds and episodes at which this difference would separate.
    from futureduet.eval.power import seeds_to_separate_welch

    assert d["over_seeds"]["seeds_to_separate"] == seeds_to_separate_welch(0.45, 0.4 * 0.5**0.5, 0.1 * 0.5**0.5) > 2
    assert 0 < d["episodes_to_separate"] < 40  # separated at 20 episodes per model already
    assert f"about {d['over_seeds']['seeds_to_separate']} training seeds per model" in (tmp_path / "cmp" / "compare.md").read_text()
    assert main(["summary", "--cell", f"one={tmp_path / 'cmp'}", "--out", str(tmp_path / "sum")]) == 0
    md = (tmp_path / "sum" / "summary.md").read_text()
    assert "| +0.450 [" in md and "] no |" in md and "1 cells with >= 2 seeds per model" in md
    assert f"] no | {d['over_seeds']['seeds_to_separate']} |" in md  # the planning column
    # Unequal seed counts are printed per model, in column order (2 seeds of a, 1 of b), not as a sorted set.
    assert main(["compare", "--model", f"a={tmp_path / 'a*'}", "--model", f"b={tmp_path / 'b0'}",
                 "--out", str(tmp_path / "cmp21")]) == 0
    assert main(["summary", "--cell", f"uneven={tmp_path / 'cmp21'}", "--out", str(tmp_path / "sum21")]) == 0
    assert "| uneven | 1 | 2/1 |" in (tmp_path / "sum21" / "summary.md").read_text()
    # A compare.json from before the planning figure: the summary recomputes it from the seed means.
    old = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    del old["differences"]["a - b"]["over_seeds"]["seeds_to_separate"]
    (tmp_path / "cmp" / "compare.json").write_text(json.dumps(old))
    assert main(["summary", "--cell", f"one={tmp_path / 'cmp'}", "--out", str(tmp_path / "sum")]) == 0
    assert f"] no | {d['over_seeds']['seeds_to_separate']} |" in (tmp_path / "sum" / "summary.md").read_text()


@pytest.mark.parametrize("edit, message", [
    (lambda r: r["tasks"]["push"].update(episodes="2"), "need integers 0 <= successes <= episodes"),
    (lambda r: r["tasks"]["push"].update(successes=3), "need integers 0 <= successes <= episodes"),
    (lambda r: r["tasks"]["push"].update(successes=True), "need integers"),
    (lambda r: r["tasks"]["push"].update(success=0.9), "is not successes / episodes = 2/2"),
    (lambda r: r["tasks"]["push"].pop("episodes"), "needs success, successes and episodes"),
    (lambda r: r.update(tasks={}), "non-empty object"),
    (lambda r: r.update(mean_success="half"), "mean_success must be a number"),
    (lambda r: r["task_seeds"].update(push=[1]), "one integer seed per episode"),
])
def test_malformed_results_are_refused_by_file_task_and_field(tmp_path, edit, message):
    _results(tmp_path / "a", {"push": [True, False]})
    _results(tmp_path / "b", {"push": [True, True]})
    f = tmp_path / "b" / "results.json"
    r = json.loads(f.read_text())
    edit(r)
    f.write_text(json.dumps(r))
    with pytest.raises(CompareError, match=message) as err:
        compare([("a", str(tmp_path / "a")), ("b", str(tmp_path / "b"))])
    assert str(f) in str(err.value)
