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
    assert r["mfu"] is None  # no known peak for a CPU
    table = summarize(tmp_path)
    assert args[1] in table and "step ms" in table


def test_gpu_bench_script_is_valid_bash():
    subprocess.run(["bash", "-n", str(ROOT / "scripts" / "gpu_bench.sh")], check=True)


def test_bad_preset_is_a_clear_error(tmp_path, capsys):
    assert main(["--config", "nope", "--out", str(tmp_path / "x.json")]) == 2
    assert "error" in capsys.readouterr().err
