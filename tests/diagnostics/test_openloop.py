"""`diagnose openloop` on a real (random-weight) tiny checkpoint and a real mw-quick demo dataset."""

import json
import shutil

import numpy as np
import pytest

from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.data.normalization import Normalizer
from futureduet.diagnostics.openloop import OpenLoopConfig, episode_rows, resolve_split, run_openloop


def test_openloop_scores_every_frame_against_the_data_and_the_mean(quick_demos, tiny_checkpoint, tmp_path):
    data, _ = quick_demos
    res = run_openloop(OpenLoopConfig(checkpoint=str(tiny_checkpoint), data=str(data), out=str(tmp_path),
                                      episodes_per_task=1, progress=False))
    saved = json.loads((tmp_path / "openloop.json").read_text())
    assert saved == json.loads(json.dumps(res)) and (tmp_path / "openloop.md").read_text().count("|") > 20
    ds = LeRobotDataset(data)
    norm = Normalizer.from_dict(json.loads((tiny_checkpoint / "norm_stats.json").read_text()))
    mean = norm.normalize("action", np.asarray(norm.stats["action"].mean, np.float32))
    assert len(res["tasks"]) == 4 and res["replan_steps"] == 8 and res["split"] == "unknown"
    for task, row in res["tasks"].items():
        (ep,) = row["episodes"]
        actions = norm.normalize("action", ds.vector(ep, "action")).astype(np.float64)
        assert ds.task(ep) == task and row["actions"] == len(actions)  # every frame's action is scored once
        assert row["mean_action_mse"] == pytest.approx(np.mean((actions - mean) ** 2), abs=1e-4)
        assert row["task_mean_mse"] == pytest.approx(np.mean((actions - actions.mean(0)) ** 2), abs=1e-4)
        assert row["policy_over_mean"] == pytest.approx(row["policy_mse"] / row["mean_action_mse"], rel=1e-2)
        assert len(row["per_dim_policy_mse"]) == 4


def test_openloop_rows_are_the_policy_chunks_a_client_would_get(quick_demos, tiny_policy):
    data, _ = quick_demos
    ds = LeRobotDataset(data)
    ep = ds.episodes[0].index
    session = tiny_policy.new_session(seed=3)
    pred, true = episode_rows(session, ds, ep, replan=8)
    # The first chunk: a fresh episode shown frame 0, as a client that resets would see it.
    fresh = tiny_policy.new_session(seed=3)
    fresh.reset()
    obs = {"observation/image": ds.frames(ep, "observation.images.main", [0])[0],
           "observation/wrist_image": ds.frames(ep, "observation.images.wrist", [0])[0],
           "observation/state": ds.vector(ep, "observation.state")[0], "prompt": ds.task(ep)}
    first = fresh._s.normalizer.normalize("action", fresh.infer(obs)["actions"][:8])
    np.testing.assert_allclose(pred[:8], first, rtol=0, atol=1e-6)
    np.testing.assert_allclose(true, fresh._s.normalizer.normalize("action", ds.vector(ep, "action")), atol=1e-6)
    assert session.episode_steps == len(true)  # every frame reached the history


def test_split_comes_from_the_run_and_bad_input_is_one_line(quick_demos, tiny_checkpoint, tmp_path, capsys):
    data, _ = quick_demos
    run = tmp_path / "run"
    shutil.copytree(tiny_checkpoint, run / "deployed")
    (run / "checkpoints" / "step_00000002").mkdir(parents=True)
    (run / "checkpoints" / "step_00000002" / "train_config.json").write_text(json.dumps({"data": str(data)}))
    cfg = OpenLoopConfig(checkpoint=str(run / "deployed"), data=str(data), out=str(tmp_path / "o"))
    assert resolve_split(cfg) == "train"
    assert resolve_split(OpenLoopConfig(checkpoint=str(run / "deployed"), data=str(tmp_path), out="x")) == "held-out"
    assert resolve_split(OpenLoopConfig(checkpoint=str(run / "deployed"), data=str(tmp_path), out="x",
                                        split="train")) == "train"
    from futureduet.diagnostics.cli import main
    from futureduet.policy.testing import make_tiny_checkpoint

    bimanual = make_tiny_checkpoint(tmp_path / "bi", "tiny-bimanual")
    assert main(["openloop", "--checkpoint", str(bimanual), "--data", str(data), "--out", str(tmp_path / "e"),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no feature" in err[0] and "tiny-bimanual" in err[0]
    assert main(["openloop", "--checkpoint", str(tiny_checkpoint), "--data", str(data), "--out", str(tmp_path / "e"),
                 "--episodes-per-task", "0"]) == 2
    assert "--episodes-per-task must be >= 1" in capsys.readouterr().err


def test_swap_views_shows_each_episode_another_episodes_frames(quick_demos, tiny_policy, tiny_checkpoint, tmp_path):
    from futureduet.diagnostics.openloop import swapped_keys, view_donors

    data, _ = quick_demos
    ds = LeRobotDataset(data)
    cfg = tiny_policy.config
    assert swapped_keys(cfg, "none") == set() and swapped_keys(cfg, "main") == {"observation.images.main"}
    assert swapped_keys(cfg, "wrist") == {"observation.images.wrist"}
    assert swapped_keys(cfg, "all") == {"observation.images.main", "observation.images.wrist"}
    with pytest.raises(ValueError, match="--swap-views 'both'"):
        swapped_keys(cfg, "both")
    from futureduet.configs.presets import variant

    no_wrist = variant(cfg, pathway="none", wrist_target="none")
    assert swapped_keys(no_wrist, "all") == {"observation.images.main"}
    with pytest.raises(ValueError, match="reads no wrist view"):
        swapped_keys(no_wrist, "wrist")
    assert view_donors({"t": [3, 5, 9]}, [("t", 3), ("t", 9)]) == {3: 5, 9: 3}  # next by index, cyclic
    # Swapping the main view only: the policy sees episode b's main frames (its last one past its
    # end), episode a's wrist frames, state and prompt; the recorded actions stay episode a's.
    a, b = ds.episodes[0].index, ds.episodes[1].index
    pred, true = episode_rows(tiny_policy.new_session(seed=3), ds, a, replan=8, donor=b,
                              swapped={"observation.images.main"})
    fresh = tiny_policy.new_session(seed=3)
    fresh.reset()
    obs = {"observation/image": ds.frames(b, "observation.images.main", [0])[0],
           "observation/wrist_image": ds.frames(a, "observation.images.wrist", [0])[0],
           "observation/state": ds.vector(a, "observation.state")[0], "prompt": ds.task(a)}
    np.testing.assert_allclose(pred[:8], fresh._s.normalizer.normalize("action", fresh.infer(obs)["actions"][:8]),
                               rtol=0, atol=1e-6)
    own, _ = episode_rows(tiny_policy.new_session(seed=3), ds, a, replan=8)
    assert not np.allclose(pred, own)  # the random-weight model does read the view it is shown
    np.testing.assert_allclose(true, fresh._s.normalizer.normalize("action", ds.vector(a, "action")), atol=1e-6)
    # The fixture holds one episode per task: there is no other episode to take the views from.
    with pytest.raises(ValueError, match="needs >= 2 episodes of every task"):
        run_openloop(OpenLoopConfig(checkpoint=str(tiny_checkpoint), data=str(data), out=str(tmp_path),
                                    episodes_per_task=1, swap_views="main", progress=False))
    res = run_openloop(OpenLoopConfig(checkpoint=str(tiny_checkpoint), data=str(data), out=str(tmp_path),
                                      episodes_per_task=1, progress=False))
    assert res["swap_views"] == "none" and res["view_donors"] == {}
