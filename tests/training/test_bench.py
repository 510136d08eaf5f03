"""bench train writes its JSON (tiny, and the paper presets' miniatures as scripts/gpu_bench.sh runs
them), the summary table reads it, and gpu_bench.sh is valid bash. No timing is asserted."""

import json
import subprocess
from pathlib import Path

import pytest

from futureduet.bench.train_bench import main, summarize

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("args", [["--config", "tiny"], ["--config", "paper-robotwin", "--miniature",
                                                           "--gradient-checkpointing"],
                                  ["--config", "paper-libero", "--miniature"]], ids=["tiny", "robotwin", "libero"])
@pytest.mark.slow
def test_bench_train_json(tmp_path, args):
    out = tmp_path / f"train_{args[1]}.json"
    assert main([*args, "--out", str(out), "--batch-size", "1", "--steps", "1", "--warmup", "0"]) == 0
    r = json.loads(out.read_text())
    assert r["step_time_s"] > 0 and r["samples_per_s"] > 0 and r["peak_memory_gib"] > 0
    assert r["params"]["trainable"] <= r["params"]["total"] and "codec" in r["frozen"]
    assert r["flops_per_step_per_process"] and r["flops_per_step_per_process"] > 0
    # On a CPU the peak is the machine's own, measured by the GEMM probe at the model's sizes.
    probe = r["gemm_probe"]
    assert set(probe["peak_gflops"][str(r["threads"])]) == {"fp32", "bf16"}
    assert r["peak_tflops"] > 0 and 0 < r["mfu"] < 1 and "measured" in r["mfu_basis"]
    assert len(r["loadavg_before"]) == 3 and len(r["loadavg_after"]) == 3
    table = summarize(tmp_path)
    assert args[1] in table and "step ms" in table


def test_gpu_bench_script_is_valid_bash():
    subprocess.run(["bash", "-n", str(ROOT / "scripts" / "gpu_bench.sh")], check=True)


def test_bad_preset_is_a_clear_error(tmp_path, capsys):
    assert main(["--config", "nope", "--out", str(tmp_path / "x.json")]) == 2
    assert "error" in capsys.readouterr().err


def test_compare_eager_fp32_times_both_arms_in_one_run(tmp_path):
    out = tmp_path / "cmp.json"
    assert main(["--config", "tiny", "--out", str(out), "--batch-size", "1", "--steps", "2", "--warmup", "0",
                 "--mixed-precision", "bf16", "--compare-eager-fp32", "--no-probe", "--no-flops"]) == 0
    r = json.loads(out.read_text())
    assert r["mixed_precision"] == "bf16" and r["mixed_precision_reason"] == "asked"
    assert len(r["eager_fp32"]["step_time_s_all"]) == len(r["step_time_s_all"]) == 2
    assert r["speedup_vs_eager_fp32"] == pytest.approx(r["eager_fp32"]["step_time_s"] / r["step_time_s"])
    assert r["gemm_probe"] is None and r["mfu"] is None  # --no-probe: no CPU peak, so no MFU


def test_real_loop_is_timed_beside_the_fake_batch_step(tmp_path, tiny_dataset, tiny_cache):
    out = tmp_path / "real.json"
    assert main(["--config", "tiny", "--out", str(out), "--batch-size", "2", "--steps", "2", "--warmup", "1",
                 "--data", str(tiny_dataset), "--cache", str(tiny_cache), "--num-workers", "0",
                 "--no-probe", "--no-flops"]) == 0
    r = json.loads(out.read_text())["real_loop"]
    assert len(r["step_time_s_all"]) == 2 and r["step_time_s"] > 0  # warm-up and the saving last step left out
    assert r["over_fake_batch_step"] > 0 and r["data"] == str(tiny_dataset)


def test_real_loop_needs_its_cache(tmp_path, tiny_dataset, capsys):
    assert main(["--config", "tiny", "--out", str(tmp_path / "x.json"), "--data", str(tiny_dataset)]) == 2
    assert "--data and --cache go together" in capsys.readouterr().err


def test_profile_records_the_top_ops(tmp_path, capsys):
    out = tmp_path / "prof.json"
    assert main(["--config", "tiny", "--out", str(out), "--batch-size", "1", "--steps", "1", "--warmup", "0",
                 "--no-probe", "--no-flops", "--profile", "1"]) == 0
    prof = json.loads(out.read_text())["profile"]
    ops = [r["op"] for r in prof["top_ops"]]
    assert prof["steps"] == 1 and prof["op_calls_per_step"] > 1000 and len(ops) == 20
    assert any("mm" in op for op in ops)  # the linear layers are among the top ops
    shares = [r["self_cpu_share"] for r in prof["top_ops"]]
    assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1 + 1e-9
    assert "| op | self CPU share | calls/step |" in capsys.readouterr().out
