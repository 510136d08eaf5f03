"""`futureduet bench precision`: the bf16-vs-fp32 verdict from the runs' own metrics.jsonl files."""

import json

from futureduet.bench import precision_check


def _run(root, prec, seed, losses, success=None):
    run = root / prec / f"seed_{seed}" / "run"
    run.mkdir(parents=True)
    run.joinpath("metrics.jsonl").write_text("".join(json.dumps({"step": i + 1, "total": v}) + "\n"
                                                     for i, v in enumerate(losses)))
    if success is not None:
        ev = run.parent / "eval"
        ev.mkdir()
        ev.joinpath("results.json").write_text(json.dumps({"mean_success": success}))


def test_bf16_inside_the_fp32_seed_band_passes_and_outside_fails(tmp_path, capsys):
    fp = [[3.0 - 0.1 * i for i in range(20)], [3.2 - 0.1 * i for i in range(20)], [3.1 - 0.1 * i for i in range(20)]]
    for seed, c in enumerate(fp):
        _run(tmp_path, "no", seed, c, success=0.5)
    _run(tmp_path, "bf16", 0, [3.15 - 0.1 * i for i in range(20)], success=0.45)
    assert precision_check.main([str(tmp_path), "--windows", "4"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["verdict"] == "bf16 within the fp32 seed spread" and s["fp32_seeds"] == [0, 1, 2]
    assert s["success"]["bf16"] == {"0": 0.45} and s["fp32_mean_success"] == 0.5
    assert (tmp_path / "curves.png").stat().st_size > 1000
    assert "| bf16 seed 0 |" in capsys.readouterr().out
    _run(tmp_path, "bf16", 1, [3.0 - 0.1 * i for i in range(10)] + [5.0] * 10)  # diverges in the second half
    assert precision_check.main([str(tmp_path), "--windows", "4"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["verdict"] == "bf16 leaves the fp32 seed spread"
    assert s["bf16_windows_outside_fp32_range"] == {"0": [], "1": [2, 3]}


def test_missing_precision_or_short_run_is_a_clear_error(tmp_path, capsys):
    _run(tmp_path, "no", 0, [1.0] * 20)
    assert precision_check.main([str(tmp_path)]) == 2
    assert "needs runs of both precisions" in capsys.readouterr().err
    _run(tmp_path, "bf16", 0, [1.0] * 3)
    assert precision_check.main([str(tmp_path)]) == 2
    assert "3 logged steps cannot fill 10 windows" in capsys.readouterr().err
