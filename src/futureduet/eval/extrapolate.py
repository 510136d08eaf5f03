"""Where a success-against-budget trend would reach a target: a logistic fit in log budget.

`eval curve --extrapolate` answers the question a curve that stops below its target leaves open:
at the measured rate of gain, what budget would the target take? The model is the usual empirical
form of learning curves read on a log axis,

    logit(success) = a + b * log2(budget),

fitted by maximum likelihood to every training seed's pooled episodes at every measured budget
(one binomial observation per seed: the seed's mean success over tasks times its episodes), with
half a success and half a failure added to each observation so that a rate of 0 or 1 at some
budget keeps the slope finite. So `b` is the gain in log-odds per doubling of the budget. Its uncertainty comes from a two-stage
(cluster) bootstrap: at each budget the training seeds are resampled with replacement, then each
resampled seed's successes are redrawn from a binomial at its own rate, and the fit is repeated.
That sees both the evaluation noise (episodes) and the seed-to-seed spread, which is often the
larger part (docs/results.md).

What it reports per series:

* the fit (`a` is centred: log2 budget minus its mean over the observations), the fitted success
  at each measured budget, and the gain per doubling at the last budget, in success points;
* `x_at_target`: the budget where the fitted curve meets the target, with its 95% bootstrap
  interval. A resample whose slope is not positive never meets it: it counts as an infinite
  budget, so the upper end can be unbounded (None in JSON), and `never_share` is their fraction;
* `next_budget`: the fitted success at twice the last measured budget, with its interval: a
  prediction the next point of the curve can confirm or refute.

A mean over tasks hides a task that does not move: a fit of the mean lets the easy tasks' gains
carry it to any target, while the mean can never pass (number of tasks - 1 + the stuck task's
rate) / number of tasks. So `per_task` fits the same form to each task's pooled episodes, and the
mean of the task fits is the curve that meets the target (or never does, when the stuck tasks
cap it below). Its interval is a binomial bootstrap of every task's pooled episodes at every
budget (per-seed task counts are not kept by `eval compare`, so it does not see the seed spread:
read it as the narrower of the two).

This is a trend, not a measurement: three budgets say little about the shape beyond the last one
(a curve may bend down, or up once a hard task starts to move), so the docs quote it as a
planning figure beside the measured points.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit, log_expit, logit

RESAMPLES = 1000
BOOTSTRAP_SEED = 0
_SLOPE_BOUND = 30.0  # log-odds per doubling; keeps a fit of separated data finite


class ExtrapolationError(ValueError):
    """The points cannot carry a trend (one budget, a budget <= 0, no target in (0, 1))."""


def _fit(t: np.ndarray, k: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood (a, b) of logit(p) = a + b t for k successes of n at each t, with half a
    success and half a failure added to each observation (the Haldane-Anscombe correction): a task
    at 0/60 at one budget and 5/60 at the next is otherwise fitted with an infinite slope."""
    k, n = k + 0.5, n + 1.0
    def nll(theta):
        z = theta[0] + theta[1] * t
        return -float(np.sum(k * log_expit(z) + (n - k) * log_expit(-z)))

    def grad(theta):
        r = n * expit(theta[0] + theta[1] * t) - k
        return np.array([r.sum(), (r * t).sum()])

    p0 = min(max(k.sum() / n.sum(), 1e-3), 1 - 1e-3)
    res = minimize(nll, np.array([logit(p0), 0.0]), jac=grad, method="L-BFGS-B",
                   bounds=[(-_SLOPE_BOUND * 4, _SLOPE_BOUND * 4), (-_SLOPE_BOUND, _SLOPE_BOUND)])
    return float(res.x[0]), float(res.x[1])


def _crossing(a: float, b: float, target: float, centre: float) -> float:
    """Budget at which the fit meets the target; inf when the slope is not positive."""
    if b <= 0:
        return math.inf
    e = (logit(target) - a) / b + centre
    return math.inf if e > 1000 else float(2.0 ** e)


def _mean_crossing(fits: list[tuple[float, float]], target: float, centre: float, t_from: float) -> float:
    """First budget past 2**(t_from + centre) where the mean of the task fits meets the target."""
    grid = np.linspace(t_from, t_from + 40.0, 4001)  # 40 doublings past the first budget, 0.01 apart
    mean = np.mean([expit(a + b * grid) for a, b in fits], axis=0)
    hit = np.nonzero(mean >= target)[0]
    return math.inf if len(hit) == 0 else float(2.0 ** (grid[hit[0]] + centre))


def _per_task(points: list[dict], tasks: list[str], target: float, resamples: int, rng) -> dict:
    """Each task's trend on its pooled episodes; their mean's crossing and next-budget prediction."""
    t = np.array([math.log2(p["x"]) for p in points])
    centre = float(t.mean())
    t = t - centre
    t_next = math.log2(2 * max(p["x"] for p in points)) - centre
    counts = {task: (np.array([p["tasks"][task]["successes"] for p in points], dtype=float),
                     np.array([p["tasks"][task]["episodes"] for p in points], dtype=float)) for task in tasks}
    fits = {task: _fit(t, k, n) for task, (k, n) in counts.items()}
    crossings, nexts = [], []
    for _ in range(resamples):
        fb = [_fit(t, rng.binomial(n.astype(int), k / n).astype(float), n) for k, n in counts.values()]
        crossings.append(_mean_crossing(fb, target, centre, float(t.min())))
        nexts.append(float(np.mean([expit(a + b * t_next) for a, b in fb])))
    lo, hi = (float(np.percentile(crossings, q, method="inverted_cdf")) for q in (2.5, 97.5))
    t_last = float(t.max())
    x_star = _mean_crossing(list(fits.values()), target, centre, float(t.min()))
    return {
        "centre": centre,
        "tasks": {task: {"a": a, "b": b, "next_budget_success": float(expit(a + b * t_next)),
                         "gain_per_doubling_at_last": float(expit(a + b * (t_last + 1)) - expit(a + b * t_last))}
                  for task, (a, b) in fits.items()},
        "x_at_target": None if math.isinf(x_star) else x_star,
        "x_at_target_ci95": [None if math.isinf(v) else v for v in (lo, hi)],
        "never_share": float(np.mean(np.isinf(crossings))),
        "next_budget": {"x": 2 * max(p["x"] for p in points),
                        "success": float(np.mean([expit(a + b * t_next) for a, b in fits.values()])),
                        "ci95": [float(np.percentile(nexts, 2.5)), float(np.percentile(nexts, 97.5))]},
    }


def _observations(points: list[dict]) -> list[tuple[float, list[tuple[int, int]]]]:
    """Per budget, each training seed's (successes, episodes) over all its tasks."""
    out = []
    for p in points:
        seeds = p["seed_means"]
        n = round(p["pooled"]["episodes"] / len(seeds))
        out.append((p["x"], [(round(m * n), n) for m in seeds]))
    return out


def extrapolate(points: list[dict], target: float, tasks: list[str] | None = None,
                resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict:
    """The trend of one series of `eval curve` points (each with x, seed_means, pooled and, for
    the per-task trends, tasks[t] successes / episodes)."""
    if resamples < 100:
        raise ExtrapolationError(f"--resamples {resamples}: a 95% bootstrap interval needs at least 100")
    if not 0.0 < target < 1.0:
        raise ExtrapolationError(f"--extrapolate needs a --target strictly between 0 and 1, got {target}")
    xs = [p["x"] for p in points]
    if len(set(xs)) < 2:
        raise ExtrapolationError("--extrapolate needs at least two different budgets in every series")
    if min(xs) <= 0:
        raise ExtrapolationError(f"--extrapolate fits log2(budget): every budget must be > 0, got {min(xs):g}")
    obs = _observations(points)
    t = np.array([math.log2(x) for x, seeds in obs for _ in seeds])
    centre = float(t.mean())
    t = t - centre
    k = np.array([s[0] for _, seeds in obs for s in seeds], dtype=float)
    n = np.array([s[1] for _, seeds in obs for s in seeds], dtype=float)
    a, b = _fit(t, k, n)
    last = max(xs)
    t_next = math.log2(2 * last) - centre

    rng = np.random.default_rng(seed)
    crossings, nexts, slopes = [], [], []
    for _ in range(resamples):
        kb = []
        for _, seeds in obs:
            pick = rng.integers(0, len(seeds), len(seeds))
            kb += [rng.binomial(seeds[i][1], seeds[i][0] / seeds[i][1]) for i in pick]
        ab, bb = _fit(t, np.array(kb, dtype=float), n)
        slopes.append(bb)
        crossings.append(_crossing(ab, bb, target, centre))
        nexts.append(float(expit(ab + bb * t_next)))
    lo, hi = (float(np.percentile(crossings, q, method="inverted_cdf")) for q in (2.5, 97.5))
    z_last = a + b * (math.log2(last) - centre)
    x_star = _crossing(a, b, target, centre)
    finite = lambda v: None if math.isinf(v) else v  # JSON has no infinity
    return {
        "form": "logit(success) = a + b * (log2(x) - centre)",
        "a": a, "b": b, "centre": centre, "observations": len(k), "budgets": sorted(set(xs)),
        "fitted": {f"{x:g}": float(expit(a + b * (math.log2(x) - centre))) for x in sorted(set(xs))},
        "gain_per_doubling_at_last": float(expit(z_last + b) - expit(z_last)),
        "target": target,
        "x_at_target": finite(x_star),
        "x_at_target_ci95": [finite(lo), finite(hi)],
        "never_share": float(np.mean(np.array(slopes) <= 0)),
        "next_budget": {"x": 2 * last, "success": float(expit(a + b * t_next)),
                        "ci95": [float(np.percentile(nexts, 2.5)), float(np.percentile(nexts, 97.5))]},
        **({"per_task": _per_task(points, tasks, target, resamples, rng)} if tasks else {}),
        "resamples": resamples, "bootstrap_seed": seed,
    }


def curve_points(e: dict, x_max: float, num: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The fitted mean curve and (None without per-task fits) the mean of the task fits, from the
    first budget to `x_max`, evenly spaced in log2, for a plot."""
    t = np.linspace(math.log2(e["budgets"][0]), math.log2(x_max), num)
    per_task = None
    if "per_task" in e:
        pt = e["per_task"]
        per_task = np.mean([expit(v["a"] + v["b"] * (t - pt["centre"])) for v in pt["tasks"].values()], axis=0)
    return 2.0 ** t, expit(e["a"] + e["b"] * (t - e["centre"])), per_task


def _budget(v: float | None) -> str:
    if v is None:
        return "never"
    return f"{v:,.0f}" if v < 1e7 else f"{v:.1e}"


def _where(e: dict, target: float, x_label: str, never: str) -> str:
    lo, hi = e["x_at_target_ci95"]
    if e["x_at_target"] is None:
        return f"{never} (95% bootstrap interval of the budget [{_budget(lo)}, {_budget(hi)}])"
    return (f"meets {target:.3g} at ~{_budget(e['x_at_target'])} {x_label} (95% bootstrap interval "
            f"[{_budget(lo)}, {_budget(hi)}]; never in {e['never_share']:.1%} of resamples)")


def _predicted(e: dict) -> str:
    nb = e["next_budget"]
    return f"predicted at {nb['x']:g}: {nb['success']:.3f} [{nb['ci95'][0]:.2f}, {nb['ci95'][1]:.2f}]"


def sentence(e: dict, x_label: str, model: str = "") -> str:
    """Markdown lines: the mean's trend and the per-task one, where each meets the target, and
    what each predicts at the next budget."""
    head = (f"Extrapolation{f' ({model})' if model else ''}, logit(success) linear in log2({x_label}), "
            f"fitted on {len(e['budgets'])} budgets; a trend, not a measurement: read past "
            f"{e['budgets'][-1]:g} as a planning figure.")
    lines = [head, "",
             (f"* Mean success ({e['observations']} training seeds, cluster bootstrap over seeds and episodes): "
             f"{e['gain_per_doubling_at_last'] * 100:+.1f} points per doubling at {e['budgets'][-1]:g}; "
             f"{_where(e, e['target'], x_label, 'the fitted slope is not positive: never reached')}; {_predicted(e)}.")]
    if "per_task" in e:
        pt = e["per_task"]
        gains = ", ".join(f"{t} {v['gain_per_doubling_at_last'] * 100:+.1f}" for t, v in pt["tasks"].items())
        lines.append(f"* Mean of the per-task trends (pooled episodes, binomial bootstrap): "
                     f"{_where(pt, e['target'], x_label, 'the task trends level off below it (tasks stuck or falling): never reached')}; "
                     f"{_predicted(pt)}. Points per doubling at {e['budgets'][-1]:g}: {gains}.")
    return "\n".join(lines)
