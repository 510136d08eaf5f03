"""`futureduet bench latency` writes its JSON: FLOPs, the CPU's measured peaks and MFU, and with
--dtype bfloat16 the fp32 deployed graph in the same rounds. Structure only: no timing is asserted."""

import json

import pytest

from futureduet.bench.latency import main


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
