"""`futureduet serve` as a real process: ready line, round trip, SIGTERM shutdown, bad arguments."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from futureduet.client.remote import RemotePolicy, healthz
from futureduet.policy.spec import fake_policy_observation
from futureduet.serving.cli import main


def _start(checkpoint, *extra):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [
        sys.executable,
        "-m",
        "futureduet",
        "serve",
        "--checkpoint",
        str(checkpoint),
        "--port",
        "0",
        *extra,
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


def _wait_ready(proc, timeout=120.0) -> str:
    deadline = time.monotonic() + timeout
    lines = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("serving on "):
            return line.split()[-1]
    proc.kill()
    pytest.fail("server did not become ready:\n" + "".join(lines))


@pytest.mark.slow
def test_serve_process_round_trip_and_sigterm(tiny_checkpoint, tiny_policy):
    proc = _start(tiny_checkpoint, "--api-key", "k1")
    try:
        url = _wait_ready(proc)
        assert url.startswith("ws://127.0.0.1:")
        assert healthz(url) == 200
        with RemotePolicy(url, api_key="k1") as remote:
            assert remote.metadata["config_name"] == "tiny"
            out = remote.infer(fake_policy_observation(tiny_policy.config))
            assert out["actions"].shape == (16, 4) and np.isfinite(out["actions"]).all()
            assert remote.last_server_timing["infer_ms"] > 0
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=30) == 0
        log = proc.stdout.read()
        assert "server stopped" in log and "Traceback" not in log
    finally:
        if proc.poll() is None:
            proc.kill()


def test_serve_rejects_missing_checkpoint(tmp_path, capsys):
    assert main(["--checkpoint", str(tmp_path / "nope")]) == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.parametrize(
    "option, message",
    [
        (["--max-message-mb", "-1"], "--max-message-mb must be a positive number"),
        (["--max-message-mb", "nan"], "--max-message-mb must be a positive number"),
        (["--max-clients", "0"], "--max-clients must be >= 1"),
        (["--api-key", ""], "--api-key is empty"),
        (["--threads", "0"], "--threads must be >= 1"),
        (["--num-steps", "0"], "--num-steps must be >= 1"),
        (["--infer-workers", "0"], "--infer-workers must be >= 1"),
        (["--max-prompt-chars", "0"], "--max-prompt-chars must be >= 1"),
        (["--idle-timeout", "0"], "--idle-timeout must be a positive number of seconds"),
        (["--handshake-timeout", "-3"], "--handshake-timeout must be a positive number of seconds"),
        (["--port", "70000"], "--port must be in 0..65535"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--error-delay", "-0.5"], "--error-delay must be >= 0 seconds"),
    ],
)
def test_serve_refuses_nonsense_options(tiny_checkpoint, capsys, option, message):
    assert main(["--checkpoint", str(tiny_checkpoint), *option]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_serve_refuses_an_empty_key_from_the_environment(tiny_checkpoint, capsys, monkeypatch):
    monkeypatch.setenv("FUTUREDUET_API_KEY", "")
    assert main(["--checkpoint", str(tiny_checkpoint)]) == 2
    assert "--api-key is empty" in capsys.readouterr().err


def test_serve_refuses_a_corrupt_checkpoint(tiny_checkpoint, tmp_path, capsys):
    import shutil

    bad = tmp_path / "ckpt"
    shutil.copytree(tiny_checkpoint, bad)
    w = bad / "model.safetensors"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0x01
    w.write_bytes(bytes(data))
    assert main(["--checkpoint", str(bad)]) == 2
    assert "does not match its sha256" in capsys.readouterr().err


@pytest.mark.parametrize("device", ["cuda", "foo", "cuda:99"])
def test_unavailable_device_is_a_one_line_error_not_a_traceback(tiny_checkpoint, device):
    import torch

    if device.startswith("cuda") and torch.cuda.device_count() > int(device.partition(":")[2] or 0):
        pytest.skip("this machine has that CUDA device")
    proc = subprocess.run(
        [sys.executable, "-m", "futureduet", "serve", "--checkpoint", str(tiny_checkpoint), "--device", device],
        check=False, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and f"--device {device}" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
