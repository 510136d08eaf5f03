"""`eval sim` scores fairly: Wilson intervals, episode counts in every table, shared seeds."""

import json

import pytest

from futureduet.eval.stats import format_rate, rate_summary, wilson_interval


def test_wilson_interval_known_values_and_edges():
    # Reference values of the Wilson score interval (z = 1.96).
    low, high = wilson_interval(7, 10)
    assert low == pytest.approx(0.3968, abs=1e-4) and high == pytest.approx(0.8922, abs=1e-4)
    low, high = wilson_interval(0, 5)
    assert low == 0.0 and high == pytest.approx(0.4345, abs=1e-4)
    low, high = wilson_interval(5, 5)
    assert high == 1.0 and low == pytest.approx(0.5655, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    # Wider with fewer episodes, always inside [0, 1] and around the rate.
    for k, n in [(1, 3), (20, 40), (39, 40), (1, 40)]:
        lo, hi = wilson_interval(k, n)
        assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert wilson_interval(2, 4)[1] - wilson_interval(2, 4)[0] > wilson_interval(20, 40)[1] - wilson_interval(20, 40)[0]
    for bad in [(3, 2), (-1, 2), (0, -1)]:
        with pytest.raises(ValueError, match="successes"):
            wilson_interval(*bad)
    assert rate_summary([True, False, True]) == {"success": 0.6667, "successes": 2, "episodes": 3,
                                                 "ci95": [round(wilson_interval(2, 3)[0], 4),
                                                          round(wilson_interval(2, 3)[1], 4)]}
    assert format_rate(7, 10) == "0.70 [0.40, 0.89] (7/10)"


def _eval(tmp_path, name, **kw):
    from futureduet.eval.sim_eval import EvalConfig, run_eval

    base = {"policy": "expert", "suite": "mw-quick", "episodes": 2, "out": str(tmp_path / name),
            "videos": 0, "progress": False, "tasks": ("drawer-close",)}
    return run_eval(EvalConfig(**{**base, **kw}))


@pytest.mark.slow
def test_results_carry_interval_counts_and_seeds(tmp_path):
    summary = _eval(tmp_path, "a", seed=1_000_100)
    saved = json.loads((tmp_path / "a" / "results.json").read_text())
    task = saved["tasks"]["drawer-close"]
    assert task["episodes"] == 2 and task["successes"] == round(task["success"] * 2)
    assert task["ci95"] == [round(x, 4) for x in wilson_interval(task["successes"], 2)]
    assert saved["pooled"]["episodes"] == 2 and saved["task_seeds"] == {"drawer-close": [1_000_100, 1_000_101]}
    md = (tmp_path / "a" / "results.md").read_text()
    assert f"{task['successes']}/2" in md and "95% CI" in md and "pooled" in md
    assert summary["episodes_per_task"] == 2
    # Each episode file carries the task distance its success test thresholds (Meta-World obj_to_target):
    # its last value and the closest the episode came.
    ep = json.loads((tmp_path / "a" / "episodes" / "drawer-close" / "seed_1000100.json").read_text())
    d = ep["progress"]
    assert 0 <= d["min_obj_to_target"] <= d["obj_to_target"] < float("inf")
    assert task["progress"]["obj_to_target"]["episodes"] == 2


def test_progress_summary_reports_how_far_the_failed_episodes_ended():
    from futureduet.eval.sim_eval import EvalConfig, markdown_table, progress_summary, summarize
    from futureduet.sim.suites import get_suite

    rows = [{"task": "push", "seed": s, "success": ok, "length": 10, "progress": {"obj_to_target": d}}
            for s, ok, d in [(0, True, 0.01), (1, False, 0.08), (2, False, 0.20), (3, False, 0.12)]]
    got = progress_summary(rows)["obj_to_target"]
    assert got == {"median": 0.1, "episodes": 4, "median_failed": 0.12, "failed": 3}
    assert progress_summary([{"task": "push", "seed": 0, "success": False}]) == {}  # an older episode file
    cfg = EvalConfig(policy="expert", suite="mw-quick", episodes=4, out="x", tasks=("push", "drawer-close"))
    suite = get_suite("mw-quick")
    summary = summarize(cfg, [suite.task("push"), suite.task("drawer-close")], rows,
                        plan={"push": [0, 1, 2, 3], "drawer-close": []})
    md = markdown_table(summary)
    assert "obj-to-target, failed episodes" in md and "| 0.120 (3) |" in md
    assert "| drawer-close |" in md and md.split("| drawer-close |")[1].split("\n")[0].endswith("| - |")


@pytest.mark.slow
def test_seeds_from_replays_the_same_seeds_and_refuses_other_tasks(tmp_path):
    _eval(tmp_path, "a", seed=1_000_200, episodes=2)
    first = tmp_path / "a" / "results.json"
    # The second run is asked for other seeds and episode counts; --seeds-from wins.
    summary = _eval(tmp_path, "b", seed=1_000_900, episodes=1, seeds_from=str(first))
    assert summary["task_seeds"] == json.loads(first.read_text())["task_seeds"]
    done = sorted(p.name for p in (tmp_path / "b" / "episodes" / "drawer-close").iterdir())
    assert done == ["seed_1000200.json", "seed_1000201.json"]
    assert summary["seeds_from"] == str(first)
    with pytest.raises(ValueError, match="evaluated tasks"):
        _eval(tmp_path, "c", tasks=("drawer-close", "push"), seeds_from=str(first))
    with pytest.raises(ValueError, match="evaluated suite 'mw-quick'"):
        _eval(tmp_path, "d", suite="mw10", seeds_from=str(first))
    with pytest.raises(FileNotFoundError, match="no such results.json"):
        _eval(tmp_path, "e", seeds_from=str(tmp_path / "nope.json"))
    # A results.json written before task_seeds existed still gives its seed range.
    old = json.loads(first.read_text())
    del old["task_seeds"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    from futureduet.eval.sim_eval import seeds_from_results

    assert seeds_from_results(tmp_path / "old.json", "mw-quick", ["drawer-close"]) == {
        "drawer-close": [1_000_200, 1_000_201]}


def test_cli_rejects_seeds_from_with_explicit_seeds(tmp_path, capsys):
    from futureduet.eval.cli import main

    assert main(["sim", "--policy", "expert", "--suite", "mw-quick", "--seeds-from", str(tmp_path / "r.json"),
                 "--episodes", "3", "--out", str(tmp_path / "o")]) == 2
    assert "--seeds-from takes the episodes and seeds" in capsys.readouterr().err
    assert main(["sim", "--policy", "expert", "--suite", "mw-quick", "--client", "openpi",
                 "--out", str(tmp_path / "o")]) == 2
    assert "ws://" in capsys.readouterr().err
