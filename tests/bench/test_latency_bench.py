"""`futureduet bench latency` writes its JSON: FLOPs, the CPU's measured peaks and MFU, and with
--dtype bfloat16 the fp32 deployed graph in the same rounds. Structure only: no timing is asserted."""

import json
import statistics

import pytest

from futureduet.bench.latency import main, paired_ratio


@pytest.mark.filterwarnings("ignore:Mismatch dtype between input and weight:UserWarning")
def test_latency_json_has_flops_peaks_and_the_fp32_reference(tmp_path):
    out = tmp_path / "lat.json"
    assert main(["--preset", "tiny", "--out", str(out), "--runs", "1", "--warmup", "0", "--steps", "2",
                 "--dtype", "bfloat16"]) == 0
    r = json.loads(out.read_text())
    assert r["dtype"] == "bfloat16" and r["deployed_fp32_ms"] > 0 and r["speedup_vs_fp32"] > 0
    # MFU above 1 is possible: the probe and the timed calls share a machine whose load changes.
    assert r["flops_per_call"] > 0 and r["peak_gflops"] > 0 and r["mfu"] > 0
    assert set(r["gemm_probe"]["peak_gflops"]["1"]) == {"fp32", "bf16"}
    assert len(r["loadavg_before"]) == 3


def test_fp32_latency_has_no_duplicate_reference(tmp_path):
    out = tmp_path / "lat.json"
    assert main(["--preset", "tiny", "--out", str(out), "--runs", "1", "--warmup", "0", "--steps", "1",
                 "--no-probe"]) == 0
    r = json.loads(out.read_text())
    assert "deployed_fp32_ms" not in r and r["mfu"] is None and r["flops_per_call"] > 0


def test_heavy_encoder_preset_has_a_baseline(tmp_path):
    # The baseline graph keeps the preset's sizes but not its teacher encoder (it needs the separate pathway).
    out = tmp_path / "lat.json"
    assert main(["--config", "tiny-heavy-encoder", "--out", str(out), "--runs", "1", "--warmup", "0", "--steps", "1",
                 "--no-probe"]) == 0
    r = json.loads(out.read_text())
    assert r["flops_per_call"] > 0


def test_paired_ratio_cancels_load_that_drifts_between_rounds():
    # Deployed is 1% slower than the baseline in every round; the load doubles half-way. A ratio of
    # medians over an odd split of slow rounds is off; the per-round quotient is exact.
    load = [1.0] * 11 + [2.0] * 10
    base = [10.0 * x for x in load]
    dep = [10.1 * x for x in load]
    dep[3] = 10.1 * 2.0  # one deployed call caught by a load spike
    assert statistics.median(dep) / statistics.median(base) > 2  # the ratio of medians is fooled
    r = paired_ratio(dep, base)
    assert r["median"] == pytest.approx(1.01) and r["rounds"] == 21
    assert r["ci95"][0] <= 1.01 <= r["ci95"][1] and r["ci95"][1] < 1.02
    with pytest.raises(ValueError, match="equal-length"):
        paired_ratio([1.0, 2.0], [1.0])


def test_latency_json_has_the_paired_ratio(tmp_path):
    out = tmp_path / "lat.json"
    assert main(["--config", "tiny", "--out", str(out), "--runs", "3", "--warmup", "0", "--steps", "1",
                 "--no-probe"]) == 0
    r = json.loads(out.read_text())
    rp = r["ratio_paired"]
    assert rp["rounds"] == 3 and rp["ci95"][0] <= rp["median"] <= rp["ci95"][1]
    assert set(r["min_ms"]) == {"deployed", "baseline", "training_graph", "main_only"}


def test_latency_takes_a_saved_config_and_keeps_its_switches(tmp_path):
    # A trained run's config.json (here: tiny with position features and 8-px wrist patches) is timed
    # at its own sizes, and its baseline gets the same position features.
    import dataclasses

    import futureduet as fd

    cfg = fd.get_config("tiny")
    cfg = dataclasses.replace(cfg, video=dataclasses.replace(cfg.video, position_features=True),
                              wrist=dataclasses.replace(cfg.wrist, patch_size=8)).validate()
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(cfg.to_dict()))
    fast = ["--runs", "1", "--warmup", "0", "--steps", "1", "--no-probe"]
    assert main(["--config", str(run), "--out", str(tmp_path / "saved.json"), *fast]) == 0
    assert main(["--config", "tiny", "--out", str(tmp_path / "preset.json"), *fast]) == 0
    saved, preset = (json.loads((tmp_path / f"{n}.json").read_text())["params"] for n in ("saved", "preset"))
    pos = saved["baseline"]["video_dit"] - preset["baseline"]["video_dit"]
    assert pos > 0 and saved["deployed"]["video_dit"] - preset["deployed"]["video_dit"] == pos
    assert saved["deployed"]["wrist_encoder"] != preset["deployed"]["wrist_encoder"]


def test_latency_names_a_missing_config_file(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--config", str(tmp_path / "nope.json"), "--out", str(tmp_path / "x.json")])
    assert "nope.json not found" in capsys.readouterr().err
