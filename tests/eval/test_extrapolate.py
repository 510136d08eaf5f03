"""`eval curve --extrapolate`: the logistic trend in log2 budget recovers a known curve, says
"never" for a flat or falling one, sees a stuck task through the per-task fits, and refuses
points that cannot carry a trend."""

import json
import math

import pytest
from scipy.special import expit, logit

from futureduet.eval.cli import main
from futureduet.eval.compare import CompareError
from futureduet.eval.curve import curve, markdown
from futureduet.eval.extrapolate import ExtrapolationError, extrapolate


def _point(x: float, seeds: list[dict[str, tuple[int, int]]]) -> dict:
    """An `eval curve` point from each seed's per-task (successes, episodes)."""
    tasks = {}
    for t in seeds[0]:
        k, n = sum(s[t][0] for s in seeds), sum(s[t][1] for s in seeds)
        tasks[t] = {"success": k / n, "successes": k, "episodes": n}
    means = [sum(k / n for k, n in s.values()) / len(s) for s in seeds]
    k, n = sum(v["successes"] for v in tasks.values()), sum(v["episodes"] for v in tasks.values())
    return {"x": x, "tasks": tasks, "seed_means": means, "pooled": {"successes": k, "episodes": n}}


def test_a_known_logistic_curve_is_recovered_with_its_crossing_inside_the_interval():
    a, b = -1.0, 0.5  # logit p = a + b * log2(x / 1000)
    truth = lambda x: float(expit(a + b * math.log2(x / 1000)))
    n = 2000
    pts = [_point(x, [{"t": (round(truth(x) * n), n)}] * 2) for x in (1000, 2000, 4000, 8000)]
    e = extrapolate(pts, 0.9, ["t"], resamples=200)
    assert e["b"] == pytest.approx(b, abs=0.03)
    x_true = 1000 * 2 ** ((logit(0.9) - a) / b)  # ~ 1.2e5 budget units
    assert e["x_at_target"] == pytest.approx(x_true, rel=0.15)
    lo, hi = e["x_at_target_ci95"]
    assert lo < x_true < hi and e["never_share"] == 0.0
    assert e["next_budget"]["x"] == 16000
    assert e["next_budget"]["ci95"][0] < truth(16000) < e["next_budget"]["ci95"][1]
    assert e["per_task"]["x_at_target"] == pytest.approx(x_true, rel=0.15)  # one task: the same curve
    assert extrapolate(pts, 0.9, ["t"], resamples=200) == e  # the bootstrap is seeded


def test_a_flat_or_falling_curve_never_meets_the_target():
    pts = [_point(x, [{"t": (k, 50)}, {"t": (k - 2, 50)}]) for x, k in ((2000, 30), (4000, 28), (8000, 25))]
    e = extrapolate(pts, 0.9, ["t"], resamples=200)
    assert e["b"] < 0 and e["x_at_target"] is None and e["x_at_target_ci95"][1] is None
    assert e["never_share"] > 0.5
    assert "never reached" in "\n".join(markdown({"suite": "s", "setting": "clean", "tasks": ["t"], "x_label": "steps",
                                                    "target": 0.9, "points": [], "extrapolation": {"": e}}).splitlines())


def test_a_stuck_task_caps_the_per_task_trend_while_the_mean_trend_runs_on():
    """Task `easy` climbs 0.5 -> 0.9, task `stuck` stays at 0: the mean (0.25 -> 0.45) keeps
    rising in a fit of the mean, but it can never pass 0.5, and the per-task fits say so."""
    rates = {2000: 0.5, 4000: 0.7, 8000: 0.9}
    pts = [_point(x, [{"easy": (round(r * 100), 100), "stuck": (0, 100)}] * 3) for x, r in rates.items()]
    e = extrapolate(pts, 0.6, ["easy", "stuck"], resamples=200)
    assert e["b"] > 0 and e["x_at_target"] is not None  # the mean's trend crosses 0.6 somewhere
    pt = e["per_task"]
    assert pt["x_at_target"] is None and pt["never_share"] == 1.0
    assert pt["next_budget"]["success"] < 0.5 < e["next_budget"]["ci95"][1] + 0.1
    assert pt["tasks"]["stuck"]["gain_per_doubling_at_last"] == pytest.approx(0.0, abs=1e-6)


def test_points_that_cannot_carry_a_trend_are_refused(tmp_path):
    one = [_point(2000, [{"t": (5, 10)}])]
    with pytest.raises(ExtrapolationError, match="at least two different budgets"):
        extrapolate(one * 2, 0.9)
    with pytest.raises(ExtrapolationError, match="strictly between 0 and 1"):
        extrapolate(one + [_point(4000, [{"t": (6, 10)}])], 1.0)
    with pytest.raises(ExtrapolationError, match="at least 100"):
        extrapolate(one + [_point(4000, [{"t": (6, 10)}])], 0.9, resamples=10)
    with pytest.raises(ExtrapolationError, match="must be > 0"):
        extrapolate([_point(0, [{"t": (5, 10)}]), _point(4000, [{"t": (6, 10)}])], 0.9)
    with pytest.raises(CompareError, match="--extrapolate needs --target"):
        curve([(1.0, str(tmp_path / "nowhere"))], extrapolate=True)


def _results(d, successes: dict[str, list[bool]]):
    d.mkdir(parents=True)
    tasks = {t: {"success": sum(v) / len(v), "successes": sum(v), "episodes": len(v)} for t, v in successes.items()}
    (d / "results.json").write_text(json.dumps({
        "suite": "mw-quick", "setting": "clean", "tasks": tasks,
        "task_seeds": {t: list(range(1000000, 1000000 + len(v))) for t, v in successes.items()},
        "mean_success": sum(v["success"] for v in tasks.values()) / len(tasks)}))


def test_the_cli_writes_the_trend_to_json_markdown_and_a_log2_plot(tmp_path, capsys):
    for x, ks in ((1000, (4, 5)), (2000, (6, 6)), (4000, (8, 7))):
        for i, k in enumerate(ks):
            _results(tmp_path / f"s{x}_{i}", {"push": [True] * k + [False] * (10 - k), "drawer": [True] * 9 + [False]})
    out = tmp_path / "curve"
    argv = ["curve", "--target", "0.95", "--extrapolate", "--resamples", "200", "--x-label", "steps", "--out", str(out)]
    for x in (1000, 2000, 4000):
        argv += ["--point", f"{x}={tmp_path / f's{x}_*'}"]
    assert main(argv) == 0
    e = json.loads((out / "curve.json").read_text())["extrapolation"][""]
    assert e["budgets"] == [1000.0, 2000.0, 4000.0] and e["observations"] == 6 and e["b"] > 0
    assert set(e["per_task"]["tasks"]) == {"push", "drawer"}
    text = (out / "curve.md").read_text()
    assert "Extrapolation, logit(success) linear in log2(steps)" in text and "predicted at 8000:" in text
    assert (out / "curve.png").stat().st_size > 1000
    assert main(["curve", "--extrapolate", "--point", f"1000={tmp_path / 's1000_*'}", "--out", str(out)]) == 2
    assert "--extrapolate needs --target" in capsys.readouterr().err
    assert main(["curve", "--extrapolate", "--target", "0.9", "--point", f"1000={tmp_path / 's1000_*'}",
                 "--out", str(out)]) == 2
    assert "at least two different budgets" in capsys.readouterr().err


def test_a_task_at_zero_at_the_first_budget_gets_a_finite_moderate_slope():
    """0/60 then 5/60 separates the data (the plain maximum-likelihood slope is infinite); with
    the half-count correction the fit predicts a modest rise at the next budget, not a jump."""
    pts = [_point(2000, [{"peg": (0, 20)}] * 3), _point(8000, [{"peg": (2, 20)}, {"peg": (2, 20)}, {"peg": (1, 20)}])]
    e = extrapolate(pts, 0.75, ["peg"], resamples=200)
    assert 0 < e["per_task"]["tasks"]["peg"]["b"] < 5
    assert 5 / 60 < e["per_task"]["next_budget"]["success"] < 0.4
