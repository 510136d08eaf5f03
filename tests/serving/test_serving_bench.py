"""`futureduet bench serve` writes its JSON (structure only: latency is measured, never asserted)."""

import json

from futureduet.bench.serve_bench import main


def test_bench_serve_writes_latency_json(tiny_checkpoint, tmp_path):
    out = tmp_path / "bench.json"
    argv = ["--checkpoint", str(tiny_checkpoint), "--out", str(out), "--clients", "1", "2", "--abuse", "2", "2"]
    assert main(argv + ["--requests", "2", "--min-requests-per-client", "1", "--warmup", "0"]) == 0
    res = json.loads(out.read_text())
    abuse = res["abuse"]
    assert abuse["idle_clients"] == 2 and abuse["garbage_clients"] == 2 and not abuse["errors"]
    assert abuse["garbage_frames_answered"] > 0 and "p99" in abuse["round_trip_ms"]
    assert res["error_delay_s"] == 0.01
    assert [lv["clients"] for lv in res["levels"]] == [1, 2]
    for lv in res["levels"]:
        assert not lv["errors"] and lv["requests"] >= lv["clients"]
        assert {"median", "p99"} <= set(lv["round_trip_ms"]) and {"median", "p99"} <= set(lv["infer_ms"])
        assert lv["requests_per_s"] > 0


def test_bench_serve_rejects_missing_checkpoint(tmp_path):
    assert main(["--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path / "x.json")]) == 2


def test_bench_serve_abuse_row_can_be_skipped_and_counts_are_checked(tiny_checkpoint, tmp_path):
    out = tmp_path / "bench.json"
    argv = ["--checkpoint", str(tiny_checkpoint), "--out", str(out), "--clients", "1", "--requests", "1",
            "--warmup", "0", "--min-requests-per-client", "1"]
    assert main(argv + ["--abuse", "0", "0"]) == 0
    assert json.loads(out.read_text())["abuse"] is None
    assert main(argv + ["--abuse", "-1", "2"]) == 2
