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


def test_the_verdict_is_the_paired_difference_against_the_seed_to_seed_difference(tmp_path, capsys):
    fp = [[3.0 - 0.1 * i for i in range(20)], [3.2 - 0.1 * i for i in range(20)], [3.1 - 0.1 * i for i in range(20)]]
    for seed, c in enumerate(fp):
        _run(tmp_path, "no", seed, c, success=0.5)
    # Seed 0 in bf16: its fp32 twin plus 0.01, except one window pushed below the fp32 band.
    _run(tmp_path, "bf16", 0, [v + 0.01 for v in fp[0][:5]] + [v - 0.03 for v in fp[0][5:10]] +
         [v + 0.01 for v in fp[0][10:]], success=0.45)
    assert precision_check.main([str(tmp_path), "--windows", "4"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["verdict"] == "bf16 within the fp32 seed spread" and s["fp32_seeds"] == [0, 1, 2]
    assert s["bf16_windows_outside_fp32_range"] == {"0": [1]}  # the band flags it; the paired check does not
    (lo, hi), (band_lo, band_hi) = s["fp32_range"], s["fp32_band"]  # the band the check and the plot use
    assert all(abs(bl - (a - 0.1 * (b - a))) < 1e-12 and abs(bh - (b + 0.1 * (b - a))) < 1e-12
               for a, b, bl, bh in zip(lo, hi, band_lo, band_hi))
    assert s["paired_over_seed_rms"] < 0.2 and abs(s["seed_to_seed_rms"] - (0.06 / 3) ** 0.5) < 1e-9
    assert s["success"]["bf16"] == {"0": 0.45} and s["fp32_mean_success"] == 0.5
    assert (tmp_path / "curves.png").stat().st_size > 1000
    out = capsys.readouterr().out
    assert "| bf16 seed 0 |" in out and "bf16 windows outside the fp32 band: 1 of 4" in out
    _run(tmp_path, "bf16", 1, fp[1][:10] + [5.0] * 10)  # diverges from its fp32 twin in the second half
    assert precision_check.main([str(tmp_path), "--windows", "4"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["verdict"] == "bf16 leaves the fp32 seed spread" and s["paired_over_seed_rms"] > 1
    assert s["bf16_windows_outside_fp32_range"]["1"] == [2, 3]


def test_without_a_shared_seed_or_a_second_fp32_seed_there_is_no_verdict(tmp_path):
    _run(tmp_path, "no", 0, [1.0] * 20)
    _run(tmp_path, "bf16", 0, [1.0] * 20)
    assert precision_check.summarize(tmp_path)["verdict"].startswith("one fp32 seed")
    _run(tmp_path, "no", 1, [1.1] * 20)
    (tmp_path / "bf16" / "seed_0").rename(tmp_path / "bf16" / "seed_5")
    assert precision_check.summarize(tmp_path)["verdict"].startswith("no bf16 run shares a seed")


def test_missing_precision_or_short_run_is_a_clear_error(tmp_path, capsys):
    _run(tmp_path, "no", 0, [1.0] * 20)
    assert precision_check.main([str(tmp_path)]) == 2
    assert "needs runs of both precisions" in capsys.readouterr().err
    _run(tmp_path, "bf16", 0, [1.0] * 3)
    assert precision_check.main([str(tmp_path)]) == 2
    assert "3 logged steps cannot fill 10 windows" in capsys.readouterr().err
