"""Eval harness with the expert; bad input gives errors listing the valid names."""

import json
import shutil
import time

import pytest
import torch

from futureduet.sim.suites import UnknownNameError, get_suite


@pytest.mark.slow
def test_eval_expert_on_mw_quick(tmp_path):
    from futureduet.eval.sim_eval import EvalConfig, run_eval

    out = tmp_path / "ev"
    summary = run_eval(EvalConfig(policy="expert", suite="mw-quick", episodes=2, out=str(out),
                                  videos=1, progress=False))
    assert summary["mean_success"] >= 0.9
    saved = json.loads((out / "results.json").read_text())
    assert set(saved["tasks"]) == set(get_suite("mw-quick").task_names)
    assert all(v["episodes"] == 2 for v in saved["tasks"].values())
    assert saved["seeds"][0] >= 1_000_000 and saved["setting"] == "clean" and saved["policy"] == "expert"
    assert (out / "results.md").exists() and (out / "success.png").stat().st_size > 0
    assert len(list((out / "videos").glob("*.mp4"))) == 1


def test_unknown_names_list_the_valid_ones(tmp_path, capsys):
    with pytest.raises(UnknownNameError, match="button-press-topdown"):
        get_suite("mw-quick").task("button-pres")
    with pytest.raises(UnknownNameError, match="mw10"):
        get_suite("mw11")
    from futureduet.sim.cli import main

    assert main(["demos", "--suite", "mw-quick", "--tasks", "nope", "--episodes", "1",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown task 'nope'" in err and "drawer-close" in err


def test_policy_shape_mismatch_names_both_shapes():
    from futureduet.eval.sim_eval import check_policy_matches

    meta = {"input_spec": {"observation/image": {"shape": [128, 128, 3], "dtype": "uint8"},
                           "observation/state": {"shape": [4], "dtype": "float32"}},
            "action_shape": [8, 14]}
    with pytest.raises(ValueError) as e:
        check_policy_matches(meta, get_suite("mw-quick"), 64)
    msg = str(e.value)
    assert "[128, 128, 3]" in msg and "[64, 64, 3]" in msg and "[8, 14]" in msg and "4]" in msg


def test_unreachable_websocket_fails_at_start(tmp_path):
    from futureduet.eval.cli import main

    assert main(["sim", "--policy", "ws://127.0.0.1:9", "--suite", "mw-quick", "--episodes", "1",
                 "--out", str(tmp_path)]) == 2


def test_eval_seeds_must_not_overlap_demo_seeds(tmp_path):
    from futureduet.eval.sim_eval import EvalConfig, run_eval

    with pytest.raises(ValueError, match="overlaps the demo seeds"):
        run_eval(EvalConfig(policy="expert", suite="mw-quick", seed=0, out=str(tmp_path)))


def test_one_process_evaluates_each_policy_it_is_given(tmp_path):
    # --workers 1 runs episodes in this process; a second policy must not reuse the first's model.
    from futureduet.eval.sim_eval import worker_policy
    from futureduet.policy.testing import make_tiny_checkpoint

    a, b = (make_tiny_checkpoint(tmp_path / n, "tiny", seed=s) for n, s in (("a", 0), ("b", 1)))
    pa, ma = worker_policy(str(a))
    assert worker_policy(str(a))[0] is pa  # reused across episodes of the same policy
    pb, mb = worker_policy(str(b))
    assert pb is not pa and mb["checkpoint"] != ma["checkpoint"]
    # Training's periodic eval re-exports to the same directory: new weights, new model.
    time.sleep(0.01)
    for name in ("model.safetensors", "meta.json"):  # an export rewrites the weights and their sha256
        shutil.copy(a / name, b / name)
    pb2, _ = worker_policy(str(b))
    assert pb2 is not pb
    wa = next(iter(pa.model.state_dict().values()))
    assert torch.equal(next(iter(pb2.model.state_dict().values())), wa)


@pytest.mark.slow
def test_resume_with_other_settings_is_refused_and_loses_nothing(tmp_path, capsys):
    from futureduet.eval.cli import main

    out = tmp_path / "ev"
    base = ["sim", "--policy", "expert", "--suite", "mw-quick", "--tasks", "drawer-close", "--out", str(out),
            "--videos", "0", "--no-progress"]
    assert main([*base, "--episodes", "1"]) == 0
    episodes = sorted((out / "episodes").rglob("*.json"))
    assert main([*base, "--episodes", "1", "--replan-steps", "4"]) == 2
    err = capsys.readouterr().err
    assert "another evaluation" in err and "replan_steps: None -> 4" in err
    assert sorted((out / "episodes").rglob("*.json")) == episodes  # nothing written or removed
    assert main([*base, "--episodes", "2"]) == 0  # more episodes, same settings: resumes
    assert json.loads((out / "results.json").read_text())["tasks"]["drawer-close"]["episodes"] == 2


def test_num_steps_sets_the_checkpoints_flow_steps_and_only_theirs(tmp_path, capsys):
    from futureduet.eval.cli import main
    from futureduet.eval.sim_eval import load_policy
    from futureduet.policy.testing import make_tiny_checkpoint

    ckpt = make_tiny_checkpoint(tmp_path / "c", "tiny")
    pol, meta = load_policy(str(ckpt), num_steps=3)
    assert meta["num_inference_steps"] == 3 and pol._s.num_steps == 3
    with pytest.raises(ValueError, match="serve --num-steps"):
        load_policy("ws://127.0.0.1:9", num_steps=3)
    assert main(["sim", "--policy", str(ckpt), "--suite", "mw-quick", "--num-steps", "0", "--out", str(tmp_path / "e")]) == 2
    assert "--num-steps must be >= 1" in capsys.readouterr().err
    assert main(["sim", "--policy", "expert", "--suite", "mw-quick", "--temporal-ensemble", "-1",
                 "--out", str(tmp_path / "e")]) == 2
    assert "--temporal-ensemble must be a finite number >= 0" in capsys.readouterr().err
    # the resume check knows a checkpoint directory however its path is spelt
    import os

    from futureduet.eval.sim_eval import EvalConfig, check_resume_settings

    out = tmp_path / "r"
    out.mkdir()
    check_resume_settings(out, EvalConfig(policy=str(ckpt), suite="mw-quick"))
    check_resume_settings(out, EvalConfig(policy=os.path.relpath(ckpt) + "/", suite="mw-quick"))
    with pytest.raises(ValueError, match="num_steps: None -> 3"):
        check_resume_settings(out, EvalConfig(policy=str(ckpt), suite="mw-quick", num_steps=3))


def test_compile_reaches_the_worker_policy_and_only_checkpoints_take_it(tmp_path, capsys):
    # `eval sim --compile`: each worker's policy compiles its Euler step (lazily, on the first
    # infer; tests/policy/test_policy_infer.py checks the numbers), results.json says so, and a
    # policy that is not a checkpoint is refused before anything runs.
    from futureduet.eval.cli import main
    from futureduet.eval.sim_eval import EvalConfig, load_policy, summarize, worker_policy
    from futureduet.policy.testing import make_tiny_checkpoint

    ckpt = str(make_tiny_checkpoint(tmp_path / "c", "tiny"))
    eager, me = worker_policy(ckpt)
    compiled, mc = worker_policy(ckpt, compile=True)
    assert compiled is not eager  # the switch is part of the cached policy's identity
    assert mc["compiled_sampling"] is True and me["compiled_sampling"] is False
    with pytest.raises(ValueError, match="serve --compile"):
        load_policy("ws://127.0.0.1:9", compile=True)
    out = tmp_path / "e"
    assert main(["sim", "--policy", "expert", "--suite", "mw-quick", "--compile", "--out", str(out)]) == 2
    assert "--compile compiles a checkpoint's sampling" in capsys.readouterr().err
    assert not out.exists()  # refused before anything was written
    suite = get_suite("mw-quick")
    assert summarize(EvalConfig(policy=ckpt, suite="mw-quick", compile=True), suite.tasks, [])["compiled_sampling"] is True


def test_batch_is_refused_where_it_cannot_apply(tmp_path, capsys):
    from futureduet.eval.cli import main
    from futureduet.policy.testing import make_tiny_checkpoint

    ckpt = str(make_tiny_checkpoint(tmp_path / "c", "tiny"))
    base = ["sim", "--suite", "mw-quick", "--out", str(tmp_path / "e")]
    for extra, message in ((["--policy", "expert", "--batch", "2"], "is a expert policy"),
                           (["--policy", ckpt, "--batch", "0"], "--batch must be >= 1"),
                           (["--policy", ckpt, "--batch", "2", "--compile"], "do not combine")):
        assert main([*base, *extra]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


@pytest.mark.slow
def test_batched_episodes_are_the_episodes_run_one_by_one(tmp_path, monkeypatch):
    # `--batch 2` runs the same seeds with the same per-episode noise: every episode ends the same
    # way, at the same step, as with `--batch 1` (in process, and batched on 1 and 2 workers). Only
    # the rounding of the batched matmul differs, so the final distances agree closely, not bit for bit.
    # Batched episodes always run on the crash-guarded pool (eval/worker_pool.py), with one worker
    # too: their threads' rendering has crashed Mesa's GL driver in the calling process.
    from futureduet.eval import sim_eval
    from futureduet.eval.sim_eval import EvalConfig, run_eval
    from futureduet.policy.testing import make_tiny_checkpoint

    pools = []

    def spy(fn, jobs, workers, *a, **k):
        pools.append((fn.__name__, workers))
        return real_run_jobs(fn, jobs, workers, *a, **k)

    real_run_jobs = sim_eval.run_jobs
    monkeypatch.setattr(sim_eval, "run_jobs", spy)
    ckpt = str(make_tiny_checkpoint(tmp_path / "c", "tiny"))
    rows = {}
    for batch, workers in ((1, 1), (2, 1), (2, 2)):
        out = tmp_path / f"b{batch}w{workers}"
        pools.clear()
        s = run_eval(EvalConfig(policy=ckpt, suite="mw-quick", tasks=("drawer-close", "push"), episodes=2,
                                out=str(out), videos=0, progress=False, batch=batch, workers=workers))
        assert s["throughput"]["batch"] == batch and s["throughput"]["new_episodes"] == 4
        assert pools == ([] if batch == 1 else [("eval_batch_job", workers)])
        rows[batch, workers] = sorted((json.loads(f.read_text()) for f in (out / "episodes").rglob("*.json")),
                                      key=lambda r: (r["task"], r["seed"]))
        assert not any(r.get("error") for r in rows[batch, workers])
    one = rows[1, 1]
    for other in ((2, 1), (2, 2)):
        got = rows[other]
        assert [(r["task"], r["seed"], r["success"], r["length"]) for r in got] == \
            [(r["task"], r["seed"], r["success"], r["length"]) for r in one]
        for a, b in zip(got, one):
            assert a["progress"] == pytest.approx(b["progress"], rel=1e-2, abs=1e-3)


def test_render_size_follows_the_checkpoint_and_views_are_resized(tmp_path):
    # A 96 px main view beside 64 px wrist views (trained on data rendered at 96 for all cameras):
    # eval renders at the checkpoint's main side and the policy resizes the wrist view itself.
    from futureduet.eval.sim_eval import EvalConfig, resolve_image_size, run_eval
    from futureduet.policy.testing import make_tiny_checkpoint

    ckpt = make_tiny_checkpoint(tmp_path / "c96", "tiny", main_image_size=(96, 96))
    assert resolve_image_size(str(ckpt), None, None) == 96
    assert resolve_image_size(str(ckpt), None, 128) == 128  # an explicit --image-size wins
    open_spec = {"input_spec": {"observation/image": {"shape": [None, None, 3], "dtype": "uint8"}}}
    assert resolve_image_size("ws://h:1", open_spec, None) == 64
    fixed = {"input_spec": {"observation/image": {"shape": [80, 80, 3], "dtype": "uint8"}}}
    assert resolve_image_size("ws://h:1", fixed, None) == 80
    with pytest.raises(ValueError, match="--image-size must be >= 1"):
        resolve_image_size(str(ckpt), None, 0)
    wide = make_tiny_checkpoint(tmp_path / "wide", "tiny", main_image_size=(64, 96))
    with pytest.raises(ValueError, match="64x96.*pass --image-size"):
        resolve_image_size(str(wide), None, None)

    out = tmp_path / "ev"
    summary = run_eval(EvalConfig(policy=str(ckpt), suite="mw-quick", tasks=("drawer-close",), episodes=1,
                                  out=str(out), videos=0, progress=False))
    saved = json.loads((out / "results.json").read_text())
    assert saved["image_size"] == 96 and saved["tasks"]["drawer-close"]["episodes"] == 1
    assert summary["mean_success"] in (0.0, 1.0)
