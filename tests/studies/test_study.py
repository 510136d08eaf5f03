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


@pytest.mark.slow
def test_tiny_study_runs_end_to_end_and_resumes(quick_demos, tmp_path, capsys):
    from futureduet.data.lerobot_dataset import LeRobotDataset
    from futureduet.targets.build import build_cache, verify_cache

    data, _ = quick_demos
    out = tmp_path / "study"
    args = ["study", "run", "wrist", "--out", str(out), "--data", str(data), "--setting", "clean", "--tasks", "drawer-close",
            "--arms", "main-only,separate", "--train-steps", "2", "--batch-size", "2", "--eval-episodes", "1",
            "--readout-queries", "2", "--no-progress"]
    # A cache build killed part-way (cache.json is written first, a shard is missing) is finished,
    # not taken for done (the runner used to skip any cache with a cache.json).
    s = Study(StudyConfig(study="wrist", out=str(out), data=str(data), setting="clean", tasks=("drawer-close",),
                          arms=("main-only",)))
    arm = s.spec.arm("main-only")
    cache = s.cache_dir(arm)
    build_cache(s.arm_config(arm), data, cache, rank=0, world=1)
    next((cache / "shards").glob("*.safetensors")).unlink()
    assert cli(args) == 0, capsys.readouterr().err
    assert verify_cache(cache, s.arm_config(arm), data) == []
    res = json.loads((out / "study.json").read_text())
    assert [r["arm"] for r in res["runs"]] == ["main-only", "separate"]
    assert res["plan"]["data_fingerprint"] == LeRobotDataset(data).fingerprint()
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
    spent = {r["arm"]: (r["train_s"], r["eval_s"]) for r in res["runs"]}
    assert all(t > 0 and e > 0 for t, e in spent.values()), spent
    assert cli(args) == 0  # re-running resumes: nothing is retrained
    assert model.stat().st_mtime_ns == stamp
    res = json.loads((out / "study.json").read_text())  # and its cost is still the whole job's
    assert {r["arm"]: (r["train_s"], r["eval_s"]) for r in res["runs"]} == spent
    assert "CPU time of 2 arm-seed(s)" in (out / "study.md").read_text()
    # Another command in the same directory (another seed) keeps the earlier commands' runs in the
    # table; runs made under other conditions (here: fewer training steps) are not counted.
    i = args.index("--readout-queries")
    one_more = args[:i] + args[i + 2:]
    one_more[one_more.index("main-only,separate")] = "main-only"
    assert cli([*one_more, "--seeds", "1"]) == 0
    res = json.loads((out / "study.json").read_text())
    assert [(r["arm"], r["seed"]) for r in res["runs"]] == [("main-only", 0), ("main-only", 1), ("separate", 0)]
    assert res["plan"]["earlier_runs"] == ["main-only/seed_0", "separate/seed_0"] and res["plan"]["seeds"] == [0, 1]
    assert res["summary"]["main-only"]["episodes"] == 2 and "| `separate` |" in (out / "study.md").read_text()
    one_more[one_more.index("--train-steps") + 1] = "3"
    assert cli([*one_more, "--seeds", "1"]) == 0
    res = json.loads((out / "study.json").read_text())
    assert [(r["arm"], r["seed"]) for r in res["runs"]] == [("main-only", 1)] and "earlier_runs" not in res["plan"]


def test_bad_study_input_is_named(tmp_path, capsys):
    assert cli(["study", "run", "wrst", "--out", str(tmp_path), "--dry-run"]) == 2
    assert "studies: ['baseline', 'factorial', 'wrist']" in capsys.readouterr().err
    assert cli(["study", "run", "wrist", "--arms", "nope", "--out", str(tmp_path), "--dry-run"]) == 2
    assert "has no arm 'nope'" in capsys.readouterr().err


def _work(**kw):
    from futureduet.studies.budget import Work

    base = {"arms": ("main-only", "unified", "separate", "separate-rgb", "separate-latent", "heavy-encoder"),
            "seeds": (0, 1, 2), "eval_episodes": 20, "tasks": 3, "demo_episodes": 50, "train_steps": 3000,
            "batch_size": 8, "teacher_steps": 100, "need_demos": True, "need_teacher": True, "cache_groups": {},
            "parallel": 2, "drop_order": STUDIES["wrist"].drop_order}
    return Work(**{**base, **kw})


def test_budget_cuts_episodes_then_seeds_then_arms_and_says_so():
    from futureduet.studies.budget import Costs, estimate_hours, fit

    c = Costs()
    full = estimate_hours(_work(), c)
    w, cut, est = fit(_work(), c, full + 0.01)
    assert cut == [] and w == _work() and est <= full + 0.01
    # A little less: evaluation episodes first, never below what keeps >= 50 per task and arm (17 x 3 seeds).
    w, cut, est = fit(_work(), c, full - 0.08)
    assert w.seeds == (0, 1, 2) and 17 <= w.eval_episodes < 20 and cut[0].startswith("evaluation episodes")
    # Much less: seeds go next, then episodes down to 5, then arms in the study's drop order.
    w, cut, _ = fit(_work(), c, full / 3)
    assert len(w.seeds) < 3 and len(w.arms) == 6 and any("training seeds" in x for x in cut)
    w, cut, est = fit(_work(), c, estimate_hours(_work(seeds=(0,), eval_episodes=5), c) / 2)
    assert w.seeds == (0,) and w.eval_episodes == 5
    assert w.arms == ("main-only", "separate-latent")  # the two ends of the paper's ordering stay longest
    assert cut[-1] == "arms dropped: unified, separate, separate-rgb, heavy-encoder"
    with pytest.raises(ValueError, match="even the smallest plan"):
        fit(_work(), c, 0.01)
    # Work already done costs nothing.
    done = frozenset((a, s) for a in _work().arms for s in (0, 1, 2))
    assert estimate_hours(_work(trained=done), c) < full / 2


def test_a_resumed_job_counts_the_compute_of_every_command_that_worked_on_it(tmp_path):
    """A job killed mid-evaluation and resumed used to report only the resuming command's wall
    time (0 s of training). The cost is read from the job's own records instead: each training step
    once (a resumed training rewrites the steps after its last checkpoint), every episode."""
    from futureduet.studies.budget import spent_seconds
    from futureduet.studies.report import cpu_time

    run, ev = tmp_path / "run", tmp_path / "eval"
    run.mkdir()
    rows = [{"step": s, "act": 1.0, "step_time_s": 2.0} for s in (1, 2, 3)]
    rows += [{"step": 3, "act": 1.0, "step_time_s": 1.5}, {"step": 3, "eval_loss": 0.1}]  # resumed at step 2
    (run / "metrics.jsonl").write_text("\n".join(map(json.dumps, rows)) + '\n{"step": 4, "act"')  # cut by a kill
    for task, n in (("a", 2), ("b", 1)):
        (ev / "episodes" / task).mkdir(parents=True)
        for i in range(n):
            (ev / "episodes" / task / f"seed_{i}.json").write_text(json.dumps({"success": True, "seconds": 3.5}))
    got = spent_seconds(run, ev)
    assert got == {"train_s": 5.5, "eval_s": 10.5}
    assert spent_seconds(tmp_path / "none", tmp_path / "none") == {"train_s": 0.0, "eval_s": 0.0}
    cost = cpu_time([{"arm": "x", **got}, {"arm": "y", "train_s": 3600 - 5.5, "eval_s": 7200 - 10.5}, {"arm": "old"}])
    assert cost["runs"] == 2 and cost["unknown"] == 1
    assert cost["train_h"] == pytest.approx(1.0) and cost["hours"] == pytest.approx(3.0)


def test_budget_dry_run_prints_what_it_cut(tmp_path, capsys):
    args = ["study", "run", "wrist", "--suite", "mw10", "--seeds", "0,1,2", "--eval-episodes", "20", "--out",
            str(tmp_path), "--dry-run", "--train-steps", "600"]
    assert cli(args) == 0
    full = json.loads(capsys.readouterr().out)["estimate_hours"]
    budget = round(full / 5, 2)  # 18 jobs on 2 lanes: a fifth fits only the first seed
    assert cli(args + ["--budget-hours", str(budget)]) == 0
    cap = capsys.readouterr()
    plan = json.loads(cap.out)
    assert f"--budget-hours {budget:g}: cut" in cap.err and plan["budget"]["cut"] != ["nothing"]
    assert plan["estimate_hours"] <= budget and plan["seeds"] == [0]
    # Below the smallest all-arms plan (1 seed, 5 episodes) arms go.
    smallest = [*args[:args.index("--seeds")], "--seeds", "0", "--eval-episodes", "5", *args[args.index("--out"):]]
    assert cli(smallest) == 0
    tight = json.loads(capsys.readouterr().out)["estimate_hours"] - 0.02
    assert cli(args + ["--budget-hours", f"{tight:.2f}"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["estimate_hours"] <= tight and len(plan["arms"]) < 6
    assert cli(args + ["--budget-hours", "100"]) == 0
    assert json.loads(capsys.readouterr().out)["budget"]["cut"] == ["nothing"]
    assert cli(args + ["--compile-eval", "--eval-batch", "8"]) == 0  # the switches reach the plan
    plan = json.loads(capsys.readouterr().out)
    assert plan["compile_eval"] is True and plan["eval_batch"] == 8


def _fake_result(tmp_path):
    from futureduet.studies.report import summarize_runs

    s = Study(StudyConfig(study="wrist", out=str(tmp_path), arms=("main-only", "separate"), seeds=(0, 1),
                          eval_episodes=4, tasks=("drawer-close", "push")))
    plan = s.plan()
    runs = [{"arm": a, "seed": seed, "mean_success": m, "tasks": {"drawer-close": 2 * m, "push": 0.0},
             "episodes_per_task": 4, "deployed_params": 1_000_000 + 1000 * i, "infer_ms": 90.0}
            for i, (a, seed, m) in enumerate([("main-only", 0, 0.25), ("main-only", 1, 0.125),
                                              ("separate", 0, 0.5), ("separate", 1, 0.375)])]
    return {"plan": plan, "runs": runs, "summary": summarize_runs(runs, ["main-only", "separate"], s.tasks)}


def _write_studies(root, **results):
    """Each result as root/<name>/study.json."""
    for name, result in results.items():
        (root / name).mkdir()
        (root / name / "study.json").write_text(json.dumps(result))


def test_study_report_regenerates_the_table_from_study_json(tmp_path, capsys):
    from futureduet.eval.stats import wilson_interval
    from futureduet.studies.report import markdown

    result = _fake_result(tmp_path)
    (tmp_path / "study.json").write_text(json.dumps(result))
    out = tmp_path / "tables.md"
    assert cli(["study", "report", str(tmp_path), "--out", str(out)]) == 0
    text = out.read_text()
    assert text == markdown(json.loads(json.dumps(result))) and text in capsys.readouterr().out
    assert "| `separate` | 87.5 ± 17.7 | 0.0 ± 0.0 | **43.8 ± 8.8** |" in text
    lo, hi = wilson_interval(7, 16)  # 0.4375 of 2 seeds x 2 tasks x 4 episodes
    assert f"{100 * lo:.0f}-{100 * hi:.0f} (n=16)" in text
    assert cli(["study", "report", str(tmp_path / "nope.json")]) == 2
    assert "no study.json there" in capsys.readouterr().err


def test_study_report_merges_runs_of_one_study_and_refuses_mismatches(tmp_path, capsys):
    from futureduet.studies.report import regenerate

    full = _fake_result(tmp_path / "x")
    a, b = json.loads(json.dumps(full)), json.loads(json.dumps(full))
    a["runs"] = [r for r in full["runs"] if r["seed"] == 0]  # seed 0 of both arms
    b["runs"] = [r for r in full["runs"] if r["arm"] == "separate"]  # both seeds of one arm, seed 0 again
    b["plan"]["arms"] = [x for x in full["plan"]["arms"] if x["name"] == "separate"]
    b["plan"]["compile_eval"] = True  # a speed switch: no obstacle
    b["runs"][0].update(train_s=7200.0, eval_s=3600.0)  # seed 0 re-reported with its cost, which a lacked
    _write_studies(tmp_path, a=a, b=b)
    save = tmp_path / "merged"
    assert cli(["study", "report", str(tmp_path / "a"), str(tmp_path / "b"), "--merge", "--save", str(save)]) == 0
    merged = json.loads((save / "study.json").read_text())
    assert [(r["arm"], r["seed"]) for r in merged["runs"]] == [("main-only", 0), ("separate", 0), ("separate", 1)]
    assert merged["plan"]["seeds"] == [0, 1] and len(merged["plan"]["merged_from"]) == 2
    assert merged["runs"][1]["train_s"] == 7200.0 and "CPU time of 1 arm-seed(s): 3.0 h" in (save / "study.md").read_text()
    assert merged["summary"]["separate"]["overall"]["n"] == 2 and merged["summary"]["main-only"]["overall"]["n"] == 1
    text = capsys.readouterr().out
    assert "| `separate` | 87.5 ± 17.7 | 0.0 ± 0.0 | **43.8 ± 8.8** |" in text and "| `main-only` | 50.0 | 0.0 | **25.0** |" in text
    assert (save / "study.png").is_file() and regenerate(merged) in (save / "study.md").read_text() + "\n"
    assert cli(["study", "report", str(save)]) == 0  # the saved merge regenerates like any study
    assert "Merged from:" in capsys.readouterr().out
    # Merging the merge again with one of its sources (how results/ grows) lists each source once.
    assert cli(["study", "report", str(save), str(tmp_path / "b"), "--merge", "--save", str(save)]) == 0
    again = json.loads((save / "study.json").read_text())["plan"]["merged_from"]
    assert sorted(again) == sorted(merged["plan"]["merged_from"]) and len(again) == 2
    capsys.readouterr()

    def refused(result, message):
        (tmp_path / "c").mkdir(exist_ok=True)
        (tmp_path / "c" / "study.json").write_text(json.dumps(result))
        assert cli(["study", "report", str(tmp_path / "a"), str(tmp_path / "c"), "--merge"]) == 2
        assert message in capsys.readouterr().err

    other = json.loads(json.dumps(b))
    other["plan"]["setting"] = "clean"
    refused(other, "'setting' differs")
    other = json.loads(json.dumps(b))
    other["runs"][0]["mean_success"] = 0.9  # seed 0 of `separate`, also in a, with another result
    refused(other, "arm 'separate' seed 0 has different results")
    other = json.loads(json.dumps(b))
    other["plan"]["arms"][0]["cache"] = "another"
    refused(other, "arm 'separate' is another model there")
    other = json.loads(json.dumps(b))
    other["plan"]["data"], a["plan"]["data"] = "/d2", "/d1"
    (tmp_path / "a" / "study.json").write_text(json.dumps(a))
    refused(other, "trained on other demos")
    # With content fingerprints, the content decides: the same demos elsewhere merge, other demos
    # at the same path do not.
    other["plan"]["data_fingerprint"] = a["plan"]["data_fingerprint"] = "f" * 64
    (tmp_path / "a" / "study.json").write_text(json.dumps(a))
    (tmp_path / "c" / "study.json").write_text(json.dumps(other))
    assert cli(["study", "report", str(tmp_path / "a"), str(tmp_path / "c"), "--merge"]) == 0, capsys.readouterr().err
    other["plan"]["data"], other["plan"]["data_fingerprint"] = "/d1", "e" * 64
    refused(other, "content fingerprint eeeeeeeeeeee against ffffffffffff")
    (tmp_path / "c" / "study.json").write_text("{not json")
    assert cli(["study", "report", str(tmp_path / "c")]) == 2 and "not valid JSON" in capsys.readouterr().err
    assert cli(["study", "report", str(tmp_path / "a"), str(tmp_path / "b"), "--save", str(save)]) == 2
    assert "give one path, or --merge" in capsys.readouterr().err


def test_progress_line_has_an_eta_per_arm(tmp_path):
    from futureduet.studies.budget import Costs
    from futureduet.studies.progress import Progress

    a, b = tmp_path / "a", tmp_path / "b"
    for d, stage in ((a, "train"), (b, "eval")):
        (d / "run").mkdir(parents=True)
        (d / "status.json").write_text(json.dumps({"stage": stage}))
    (a / "run" / "metrics.jsonl").write_text("".join(json.dumps({"step": i, "act": 1.0}) + "\n" for i in range(1, 31)))
    (b / "eval" / "episodes" / "push").mkdir(parents=True)
    for i in range(3):
        (b / "eval" / "episodes" / "push" / f"seed_{i}.json").write_text("{}")
    p = Progress("wrist", jobs=4, parallel=2, train_steps=600, eval_episodes=5, tasks=2, costs=Costs())
    line = p.line({"main-only/s0": a, "separate/s0": b}, done=1, queued=1)
    assert line.startswith("[study wrist: 1/4 done")
    assert "main-only/s0 train 30/600 ETA" in line and "separate/s0 eval 3/10 ep ETA" in line
    assert "study ETA ~" in line


@pytest.mark.slow
def test_study_resumes_after_the_study_process_is_killed(quick_demos, tmp_path):
    """Two arms at once; SIGKILL the study process mid-training; the re-run finishes both and
    continues the interrupted trainings from their checkpoints (the job processes stop with it)."""
    import fcntl
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    data, _ = quick_demos
    out = tmp_path / "study"
    cmd = [sys.executable, "-m", "futureduet", "study", "run", "wrist", "--out", str(out), "--data", str(data), "--setting", "clean",
           "--tasks", "drawer-close", "--arms", "main-only,separate", "--train-steps", "40", "--batch-size", "2",
           "--eval-episodes", "1", "--parallel", "2", "--progress-every", "0"]
    marker = f"FUTUREDUET_TEST_STUDY={tmp_path}"  # every process of this study carries it
    env = {**os.environ, "MUJOCO_GL": "egl", "FUTUREDUET_TEST_STUDY": str(tmp_path)}

    def processes_of_this_study() -> list[int]:
        pids = []
        for p in Path("/proc").glob("[0-9]*"):
            try:
                if marker.encode() in (p / "environ").read_bytes().split(b"\0"):
                    pids.append(int(p.name))
            except OSError:  # gone, or not ours to read
                continue
        return pids

    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ckpts = [out / "arms" / a / "seed_0" / "run" / "checkpoints" for a in ("main-only", "separate")]
    deadline = time.monotonic() + 300
    while not all(c.is_dir() and any(c.glob("step_*")) for c in ckpts) and proc.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 300 s"
        time.sleep(0.5)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    for d in ckpts:  # the job processes notice and stop: their lock is released
        lock = d.parent.parent / ".lock"
        t0 = time.monotonic()
        while True:
            with lock.open("a") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    assert time.monotonic() - t0 < 120, f"job in {d.parent.parent} still running"
                    time.sleep(0.5)
    # ... and then exit: a job process that outlived its study would wait on its pool forever.
    t0 = time.monotonic()
    while processes_of_this_study() and time.monotonic() - t0 < 60:
        time.sleep(0.5)
    assert processes_of_this_study() == [], "job processes outlived the killed study process"
    assert not (out / "study.json").is_file() or len(json.loads((out / "study.json").read_text())["runs"]) < 2
    again = subprocess.run(cmd, check=False, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    res = json.loads((out / "study.json").read_text())
    assert sorted(r["arm"] for r in res["runs"]) == ["main-only", "separate"]
    for c in ckpts:  # resumed, not restarted: every step trained once, up to the last
        rows = [json.loads(x) for x in (c.parent / "metrics.jsonl").read_text().splitlines() if x.strip()]
        steps = [r["step"] for r in rows if "act" in r]
        assert max(steps) == 40 and len(steps) == len(set(steps)), steps
    assert "ETA" in again.stderr and "[study wrist:" in again.stderr


@pytest.mark.slow
def test_a_failing_job_is_one_line_naming_its_log(quick_demos, tmp_path, capsys):
    data, _ = quick_demos
    out = tmp_path / "study"
    args = ["study", "run", "wrist", "--out", str(out), "--data", str(data), "--setting", "clean", "--tasks", "drawer-close",
            "--arms", "main-only,separate", "--train-steps", "2", "--batch-size", "100000", "--eval-episodes", "1",
            "--no-progress"]
    assert cli(args) == 2
    err = capsys.readouterr().err
    assert "2 job(s) failed" in err and "re-run the same command to resume" in err
    log = out / "arms" / "main-only" / "seed_0" / "job.log"
    assert f"(log: {log})" in err and "cannot fill one batch" in log.read_text()


def test_reused_data_of_another_setting_or_suite_is_refused(quick_demos, tmp_path):
    """The mw10 screen of 2026-12-17 trained on clean demos and was scored on the randomized
    setting (the study default) without a word; a reused dataset must match the study."""
    data, _ = quick_demos  # mw-quick, clean
    with pytest.raises(ValueError, match="holds setting 'clean' demos; this study runs setting 'randomized'"):
        Study(StudyConfig(study="wrist", out=str(tmp_path), data=str(data)))
    with pytest.raises(ValueError, match="holds suite 'mw-quick' demos"):
        Study(StudyConfig(study="wrist", out=str(tmp_path), data=str(data), suite="mw10", setting="clean"))
    Study(StudyConfig(study="wrist", out=str(tmp_path), data=str(data), setting="clean"))  # matches: fine


def _study_json(tmp_path, study, rows, tasks=("drawer-close", "push")):
    """A study.json of `study` whose runs are (arm, seed, {task: success}) rows, 4 episodes per task."""
    from futureduet.studies.report import summarize_runs

    arms = tuple(dict.fromkeys(a for a, _, _ in rows))
    plan = Study(StudyConfig(study=study, out=str(tmp_path), arms=arms, seeds=(0, 1), eval_episodes=4,
                             tasks=tasks)).plan()
    runs = [{"arm": a, "seed": s, "mean_success": sum(t.values()) / len(t), "tasks": t, "episodes_per_task": 4,
             "deployed_params": 1_000_000, "infer_ms": 90.0} for a, s, t in rows]
    return {"plan": plan, "runs": runs, "summary": summarize_runs(runs, list(arms), list(tasks))}


def test_study_report_measures_the_papers_orderings_on_matched_seeds(tmp_path, capsys):
    from futureduet.eval.compare import combine_task_differences, newcombe_diff
    from futureduet.studies.report import paper_orderings

    rows = [("main-only", 0, {"drawer-close": 0.25, "push": 0.0}), ("main-only", 1, {"drawer-close": 0.5, "push": 0.0}),
            ("separate-latent", 0, {"drawer-close": 1.0, "push": 0.25}),
            ("separate-latent", 1, {"drawer-close": 0.75, "push": 0.25}),
            ("heavy-encoder", 0, {"drawer-close": 1.0, "push": 0.5})]  # seed 0 only
    result = _study_json(tmp_path, "wrist", rows)
    got = {(o["lower"], o["higher"]): o for o in paper_orderings(result["plan"], result["runs"])}
    assert set(got) == {("main-only", "separate-latent"), ("heavy-encoder", "separate-latent")}  # the pairs that ran
    headline = got[("main-only", "separate-latent")]
    # Pooled over seeds 0 and 1: drawer-close 7/8 against 3/8, push 2/8 against 0/8.
    d, ci = combine_task_differences([newcombe_diff(7, 8, 3, 8), newcombe_diff(2, 8, 0, 8)])
    assert headline["diff"] == pytest.approx(0.375) == pytest.approx(d) and headline["ci95"] == pytest.approx(list(ci))
    assert headline["paper_diff"] == pytest.approx(69.7 - 34.3) and headline["seeds"] == [0, 1]
    assert headline["verdict"] == ("reproduces (separated)" if ci[0] > 0 else "same direction, not separated")
    assert headline["per_seed"] == pytest.approx([0.5, 0.25])  # seed 0: 0.625 - 0.125, seed 1: 0.5 - 0.25
    # Planning: mean 0.375, sd 0.177 per seed; t(0.975, 2) 0.177 / sqrt(3) = 0.44 > 0.375, t(0.975, 3) 0.177 / 2 = 0.28.
    assert headline["seeds_to_separate"] == 4
    heavy = got[("heavy-encoder", "separate-latent")]  # matched on seed 0 only: 4/4 vs 4/4, 1/4 vs 2/4
    assert heavy["seeds"] == [0] and heavy["diff"] == pytest.approx(-0.125)
    assert heavy["verdict"] == "reversed, not separated" and heavy["seeds_to_separate"] is None  # one seed
    (tmp_path / "study.json").write_text(json.dumps(result))
    assert cli(["study", "report", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "| `main-only` < `separate-latent` | +37.5" in text and "| +35.4 | 0, 1 | +50.0 / +25.0 |" in text
    assert "| 34.3 (Fig. 4) |" in text  # the paper's number beside the arm
    assert "| reproduces (separated) | 4 |" in text or "| same direction, not separated | 4 |" in text
    assert "| reversed, not separated | - |" in text and "Seeds to separate:" in text


def test_factorial_main_effects_pool_every_arm_on_the_seeds_all_of_them_ran(tmp_path, capsys):
    """The 2 x 2 x 2 design's main effects: each side pools its arms' episodes, so the pathway
    effect uses all eight arms at once and its interval is narrower than any one ordering's."""
    import statistics

    from scipy.stats import t

    from futureduet.eval.compare import combine_task_differences, newcombe_diff
    from futureduet.studies.report import main_effects, paper_orderings

    targets = ("rgb", "mask", "skeleton", "mask+skeleton")
    rows = [(f"unified-{n}", seed, {"drawer-close": 0.5, "push": 0.25}) for n in targets for seed in (0, 1, 2)]
    rows += [(f"separate-{n}", seed, {"drawer-close": 0.5 if seed == 2 else 0.75, "push": 0.5})
             for n in targets for seed in (0, 1, 2)]
    result = _study_json(tmp_path, "factorial", rows)
    got = {e["effect"].split(" ")[0]: e for e in main_effects(result["plan"], result["runs"])}
    assert set(got) == {"separate", "masks", "skeletons", "any"}
    path = got["separate"]
    # Pooled over 4 arms x 3 seeds x 4 episodes a side: drawer-close 32/48 against 24/48, push 24/48 against 12/48.
    d, ci = combine_task_differences([newcombe_diff(32, 48, 24, 48), newcombe_diff(24, 48, 12, 48)])
    assert path["diff"] == pytest.approx(d) == pytest.approx((8 / 48 + 12 / 48) / 2) and path["ci95"] == pytest.approx(list(ci))
    assert path["seeds"] == [0, 1, 2] and path["per_seed"] == pytest.approx([0.25, 0.25, 0.125])
    assert path["episodes"] == [96, 96] and path["paper_diff"] == pytest.approx(77.9 - 72.425)
    half = t.ppf(0.975, 2) * statistics.stdev([0.25, 0.25, 0.125]) / 3 ** 0.5  # Student t over the 3 seeds
    assert path["ci95_over_seeds"] == pytest.approx([d - half, d + half])
    assert path["seeds_to_separate"] == 3  # already separated over its 3 seeds: the half-width is below d
    assert half < d
    one = next(o for o in paper_orderings(result["plan"], result["runs"]) if o["lower"] == "unified-rgb"
               and o["higher"] == "separate-rgb")
    assert one["diff"] == pytest.approx(path["diff"]) and path["ci95"][1] - path["ci95"][0] < one["ci95"][1] - one["ci95"][0]
    assert got["masks"]["diff"] == 0.0 and got["masks"]["verdict"] == "no difference"
    assert got["any"]["episodes"] == [2 * 3 * 8, 6 * 3 * 8]  # RGB alone: 2 arms; any target: 6 arms
    # An arm without seed 2: every effect that pools it is measured on seeds 0 and 1 only (balanced).
    result["runs"] = [r for r in result["runs"] if (r["arm"], r["seed"]) != ("unified-mask", 2)]
    got = {e["effect"].split(" ")[0]: e for e in main_effects(result["plan"], result["runs"])}
    assert got["separate"]["seeds"] == [0, 1] and got["separate"]["diff"] == pytest.approx(0.25)
    assert got["separate"]["ci95_over_seeds"] is None  # two seeds: no t interval
    (tmp_path / "study.json").write_text(json.dumps(result))
    assert cli(["study", "report", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "| separate pathway (over unified), every target set | +25.0 [" in text and "| 64 / 64 | 0, 1 |" in text
    assert cli(["study", "report", str(tmp_path), "--save", str(tmp_path / "saved")]) == 0  # and its forest plot
    assert (tmp_path / "saved" / "effects.png").stat().st_size > 1000
    assert json.loads((tmp_path / "saved" / "study.json").read_text())["effects"][0]["seeds"] == [0, 1]
    wrist = _study_json(tmp_path, "wrist", [("main-only", 0, {"drawer-close": 0.5, "push": 0.0})])
    assert main_effects(wrist["plan"], wrist["runs"]) == []


def test_equal_success_counts_are_no_difference_not_a_direction(tmp_path):
    """Per task 0/20 vs 1/20, 3/20 vs 2/20, 7/20 vs 7/20: the same 10 of 60 successes, whose
    combined difference comes out ~-5e-18 in floating point; it must read as a tie."""
    from futureduet.studies.report import paper_orderings

    tasks = ("button-press-topdown", "drawer-close", "push")
    rows = [("heavy-encoder", 0, dict(zip(tasks, (0.05, 0.10, 0.35)))),
            ("separate-latent", 0, dict(zip(tasks, (0.0, 0.15, 0.35))))]
    result = _study_json(tmp_path, "wrist", rows, tasks=tasks)
    for r in result["runs"]:
        r["episodes_per_task"] = 20
    (tie,) = paper_orderings(result["plan"], result["runs"])
    assert tie["diff"] == 0.0 and tie["verdict"] == "no difference"


def test_study_report_merges_another_studys_arm_with_the_same_switches(tmp_path, capsys):
    fact = _study_json(tmp_path, "factorial", [("separate-mask", 0, {"drawer-close": 0.5, "push": 0.0})])
    wrist = _study_json(tmp_path, "wrist", [("separate-latent", 0, {"drawer-close": 0.75, "push": 0.25}),
                                            ("main-only", 0, {"drawer-close": 0.25, "push": 0.0})])
    _write_studies(tmp_path, f=fact, w=wrist)
    save = tmp_path / "merged"
    assert cli(["study", "report", str(tmp_path / "f"), str(tmp_path / "w"), "--merge", "--save", str(save)]) == 0
    merged = json.loads((save / "study.json").read_text())
    # The wrist study's separate-latent is the factorial's separate-rgb (same switches, same cache);
    # main-only has no factorial counterpart and is left out, and both facts are recorded.
    assert merged["plan"]["study"] == "factorial"
    assert [(r["arm"], r["seed"]) for r in merged["runs"]] == [("separate-rgb", 0), ("separate-mask", 0)]
    assert merged["plan"]["renamed_arms"] == ["wrist:separate-latent = separate-rgb"]
    assert merged["plan"]["dropped_arms"] == ["wrist:main-only"]
    assert [(o["lower"], o["higher"]) for o in merged["orderings"]] == [("separate-rgb", "separate-mask")]
    assert "Left out (no arm of this study has their switches): `wrist:main-only`" in capsys.readouterr().out
    # A different model under the same switches (another teacher, say) is still refused.
    wrist["plan"]["arms"][0]["cache"] = "another"
    (tmp_path / "w" / "study.json").write_text(json.dumps(wrist))
    fact["runs"] = []
    fact["plan"]["arms"].append({**merged["plan"]["arms"][0]})  # separate-rgb with its true cache
    (tmp_path / "f" / "study.json").write_text(json.dumps(fact))
    assert cli(["study", "report", str(tmp_path / "f"), str(tmp_path / "w"), "--merge"]) == 2
    assert "arm 'separate-rgb' is another model there" in capsys.readouterr().err


@pytest.mark.parametrize("preset", ["tiny", "tiny-bimanual"])
def test_the_baseline_study_trains_the_two_presets_of_the_headline_comparison(preset):
    from futureduet.configs import get_config

    spec = STUDIES["baseline"]
    baseline = preset.replace("tiny", "fastwam-tiny")
    for arm, want in (("fastwam", baseline), ("futureduet", preset)):
        got = spec.arm(arm).config(preset)
        assert dataclasses.replace(got, name="") == dataclasses.replace(get_config(want), name="")
    assert spec.orderings == (("fastwam", "futureduet"),)


def test_study_report_as_study_reads_a_factorial_as_the_baseline_study(tmp_path, capsys):
    rows = [(arm, s, {"drawer-close": d, "push": 0.0})
            for arm, ds in (("unified-rgb", (0.5, 0.25)), ("separate-mask+skeleton", (0.75, 1.0)), ("separate-rgb", (1.0, 1.0)))
            for s, d in zip((0, 1), ds)]
    _write_studies(tmp_path, f=_study_json(tmp_path, "factorial", rows))
    save = tmp_path / "b"
    assert cli(["study", "report", str(tmp_path / "f"), "--as-study", "baseline", "--save", str(save)]) == 0
    out = capsys.readouterr().out
    merged = json.loads((save / "study.json").read_text())
    assert merged["plan"]["study"] == "baseline" and merged["plan"]["description"] == STUDIES["baseline"].description
    assert [(r["arm"], r["seed"]) for r in merged["runs"]] == [("fastwam", 0), ("fastwam", 1), ("futureduet", 0),
                                                             ("futureduet", 1)]
    assert merged["plan"]["dropped_arms"] == ["factorial:separate-rgb"]
    (o,) = merged["orderings"]
    assert (o["lower"], o["higher"]) == ("fastwam", "futureduet") and o["diff"] == pytest.approx(0.25)  # drawer-close 7/8 - 3/8, over 2 tasks
    assert "`fastwam` < `futureduet`" in out and (save / "study.png").stat().st_size > 1000
    # a file with no arm of the target study, and an unknown study, are refused by name
    _write_studies(tmp_path, w=_study_json(tmp_path, "wrist", [("main-only", 0, {"drawer-close": 0.5, "push": 0.0})]))
    assert cli(["study", "report", str(tmp_path / "w"), "--as-study", "baseline"]) == 2
    assert "none of its arms (wrist:main-only)" in capsys.readouterr().err
    assert cli(["study", "report", str(tmp_path / "f"), "--as-study", "nope"]) == 2
    assert "unknown study 'nope'" in capsys.readouterr().err


def test_model_overrides_reach_every_arm_and_keep_studies_apart(tmp_path, capsys):
    from futureduet.studies import report

    over = ("--model.video.position-features",)
    s = Study(StudyConfig(study="baseline", out=str(tmp_path / "a"), model_overrides=over, dry_run=True))
    assert all(s.arm_config(a).video.position_features for a in s.arms)
    plain = Study(StudyConfig(study="baseline", out=str(tmp_path / "b"), dry_run=True))
    assert not any(plain.arm_config(a).video.position_features for a in plain.arms)
    assert s.plan()["model_overrides"] == list(over) and "model_overrides" not in plain.plan()
    # the same cached targets (position features are not a target field), not the same model
    assert s.cache_dir(s.arms[0]).name == plain.cache_dir(plain.arms[0]).name
    assert s.conditions(s.arms[0]) != plain.conditions(plain.arms[0])
    with pytest.raises(ValueError, match="is what the study's arms vary"):
        Study(StudyConfig(study="baseline", out=str(tmp_path / "c"), model_overrides=("--model.wrist.pathway", "unified")))
    # runs with and without the override are never merged into one table
    a = _study_json(tmp_path, "baseline", [("fastwam", 0, {"drawer-close": 0.5, "push": 0.0})])
    b = json.loads(json.dumps(a))
    b["plan"]["model_overrides"] = list(over)
    with pytest.raises(ValueError, match="'model_overrides' differs"):
        report.merge([(a, "a"), (b, "b")])
    # and the CLI takes the words after the study's own options
    assert cli(["study", "run", "baseline", "--out", str(tmp_path / "d"), "--dry-run", *over]) == 0
    assert '"model_overrides"' in capsys.readouterr().out
