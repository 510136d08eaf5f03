"""`futureduet bench serve --checkpoint DIR --out FILE.json`: serving latency and throughput.

Starts `futureduet serve`'s server in-process on a free loopback port (or targets `--url` of a
running server), then for each concurrency level (default 1, 4, 16 clients) runs that many
websocket clients at once, each sending `--requests` inference requests with a valid random
observation, and records per request:
- round trip: client send -> reply decoded (ms);
- infer_ms: the server's `server_timing.infer_ms` (time inside the policy) and queue_ms (time
  waiting for the inference worker behind other clients);
and per level the requests per second (requests / wall time). JSON holds median, p90, p99,
mean and max of both, the device, torch threads and the checkpoint's config name.
With the default single inference worker, concurrent clients queue for the model, so req/s
stays near 1000 / infer_ms while the round trip grows with the number of clients.

Abuse row (`--abuse IDLE GARBAGE`, default 8 8; `0 0` skips it): one well-behaved client's
latency while IDLE silent connections hold slots and GARBAGE clients (in a separate process, so
they do not share this process's GIL with the server) send frames the server must refuse as
fast as it answers them (random bytes, a 256 KB amplification list, deep nesting, wrong keys,
NaN states, text frames). Its p99 against the 1-client level's shows what the abuse costs.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import threading
import time
from pathlib import Path

import numpy as np


def _stats(values: list[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {}
    return {
        "median": round(float(np.median(a)), 3),
        "p90": round(float(np.percentile(a, 90)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "mean": round(float(a.mean()), 3),
        "max": round(float(a.max()), 3),
        "n": int(a.size),
    }


def _client_loop(
    url: str, api_key: str | None, obs: dict, n: int, barrier: threading.Barrier, out: list, errors: list
):
    from futureduet.client.remote import RemotePolicy

    try:
        with RemotePolicy(url, api_key=api_key) as client:
            barrier.wait(timeout=120)
            for _ in range(n):
                t0 = time.perf_counter()
                reply = client.infer(obs)
                rtt = (time.perf_counter() - t0) * 1000.0
                if reply["actions"].ndim != 2:
                    raise RuntimeError(f"bad reply shape {reply['actions'].shape}")
                timing = client.last_server_timing
                out.append((rtt, float(timing.get("infer_ms", "nan")), float(timing.get("queue_ms", "nan"))))
    except Exception as e:  # noqa: BLE001 - reported in the JSON, the bench goes on
        errors.append(f"{type(e).__name__}: {e}")
        try:
            barrier.abort()
        except threading.BrokenBarrierError:
            pass


def run_level(url: str, api_key: str | None, obs: dict, clients: int, requests: int) -> dict:
    samples: list[tuple[float, float]] = []
    errors: list[str] = []
    barrier = threading.Barrier(clients + 1)
    threads = [
        threading.Thread(target=_client_loop, args=(url, api_key, obs, requests, barrier, samples, errors))
        for _ in range(clients)
    ]
    for t in threads:
        t.start()
    try:
        barrier.wait(timeout=120)
    except threading.BrokenBarrierError:
        pass
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    return {
        "clients": clients,
        "requests": len(samples),
        "wall_s": round(wall, 3),
        "requests_per_s": round(len(samples) / wall, 3) if wall > 0 else None,
        "round_trip_ms": _stats([s[0] for s in samples]),
        "infer_ms": _stats([s[1] for s in samples]),
        "queue_ms": _stats([s[2] for s in samples]),
        "errors": errors[:5],
    }


# ----------------------------------------------------------------------------- abuse row
def _garbage_frames(obs: dict) -> list:
    from futureduet.client.codec import packb

    rng = np.random.default_rng(0)
    n = 256 * 1024
    return [
        rng.integers(0, 256, 300, dtype=np.uint8).tobytes(),  # not msgpack
        b"\xdd" + n.to_bytes(4, "big") + b"\x80" * n,  # 256 K empty maps in one list
        b"\x91" * 64 + b"\x01",  # nested 64 deep
        packb({**obs, "observation/image": np.zeros((3, 3), np.uint8)}),  # wrong shape
        packb({"junk": 1}),  # wrong keys
        packb({**obs, "observation/state": np.full(obs["observation/state"].shape, np.nan, np.float32)}),
        "not a binary frame",
    ]


def _garbage_process(url: str, api_key: str | None, clients: int, obs: dict, stop, counts) -> None:
    """Runs in a child process: `clients` threads that send garbage until `stop` is set."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    frames = _garbage_frames(obs)
    headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None

    def loop(k: int) -> None:
        sent = 0
        while not stop.is_set():
            try:
                with connect(url, open_timeout=10, max_size=None, additional_headers=headers) as ws:
                    ws.recv()
                    while not stop.is_set():
                        ws.send(frames[(k + sent) % len(frames)])
                        ws.recv(timeout=30)
                        sent += 1
            except (ConnectionClosed, OSError, TimeoutError):
                continue
        counts[k] = sent

    threads = [threading.Thread(target=loop, args=(k,), daemon=True) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)


def run_abuse(url: str, api_key: str | None, obs: dict, idle: int, garbage: int, requests: int) -> dict:
    import multiprocessing as mp

    from websockets.sync.client import connect

    headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
    silent = [connect(url, open_timeout=10, additional_headers=headers) for _ in range(idle)]
    for ws in silent:
        ws.recv()  # metadata, then silence
    ctx = mp.get_context("spawn")
    stop, counts = ctx.Event(), ctx.Array("l", max(1, garbage))
    proc = ctx.Process(target=_garbage_process, args=(url, api_key, garbage, obs, stop, counts), daemon=True)
    if garbage:
        proc.start()
        time.sleep(2.0)  # let the garbage clients connect and reach their steady rate
    try:
        level = run_level(url, api_key, obs, 1, requests)
    finally:
        stop.set()
        if garbage:
            proc.join(60)
        for ws in silent:
            ws.close()
    wall = level["wall_s"] or 1.0
    return {
        "idle_clients": idle,
        "garbage_clients": garbage,
        "garbage_frames_answered": int(sum(counts[:garbage])) if garbage else 0,
        "garbage_frames_per_s": round(sum(counts[:garbage]) / (wall + 2.0), 1) if garbage else 0.0,
        **level,
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="futureduet bench serve", description="websocket serving latency and throughput"
    )
    p.add_argument(
        "--checkpoint", required=True, help="checkpoint directory (its config shapes the requests)"
    )
    p.add_argument("--out", required=True, type=Path, help="JSON file to write")
    p.add_argument("--url", default=None, help="bench a running server instead of starting one in-process")
    p.add_argument("--api-key", default=None)
    p.add_argument("--clients", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--requests", type=int, default=40, help="requests per client at 1 client")
    p.add_argument("--min-requests-per-client", type=int, default=5)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--device", default=None)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 1 on CPU)")
    p.add_argument("--error-delay", type=float, default=None,
                   help="in-process server's --error-delay (default: the server's default)")
    p.add_argument("--abuse", type=int, nargs=2, default=[8, 8], metavar=("IDLE", "GARBAGE"),
                   help="abuse row: idle and garbage-sending clients beside one good client (0 0: skip)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if not Path(args.checkpoint).is_dir():
        print(f"futureduet bench serve: checkpoint directory not found: {args.checkpoint}", file=sys.stderr)
        return 2
    if min(args.abuse) < 0:
        print(f"futureduet bench serve: --abuse takes two counts >= 0, got {args.abuse}", file=sys.stderr)
        return 2
    import torch

    from futureduet.configs import FutureDuetConfig
    from futureduet.policy.spec import fake_policy_observation

    cfg = FutureDuetConfig.from_dict(json.loads((Path(args.checkpoint) / "config.json").read_text()))
    obs = fake_policy_observation(cfg, seed=0)
    server_thread = None
    device = "remote"
    error_delay = args.error_delay  # a running server's own setting is not known here
    if args.url is None:
        from futureduet.policy import Policy
        from futureduet.serving.server import PolicyServer, ServerConfig, ServerThread

        policy = Policy.from_pretrained(args.checkpoint, device=args.device)
        device = str(policy._s.device)
        threads = args.threads or (1 if policy._s.device.type == "cpu" else None)
        if threads:
            torch.set_num_threads(threads)
        extra = {} if args.error_delay is None else {"error_delay_s": args.error_delay}
        server_config = ServerConfig(port=0, **extra)
        error_delay = server_config.error_delay_s
        server_thread = ServerThread(
            PolicyServer(policy.new_session, policy.metadata, server_config)
        ).start()
        url = server_thread.url
    else:
        url = args.url
    try:
        if args.warmup:
            run_level(url, args.api_key, obs, 1, args.warmup)
        levels = []
        for n in args.clients:
            per_client = max(args.min_requests_per_client, args.requests // n)
            levels.append(run_level(url, args.api_key, obs, n, per_client))
            lv = levels[-1]
            print(
                f"{n:>3} client(s): {lv['requests_per_s']} req/s, round trip median {lv['round_trip_ms'].get('median')} ms "
                f"p99 {lv['round_trip_ms'].get('p99')} ms, infer median {lv['infer_ms'].get('median')} ms "
                f"p99 {lv['infer_ms'].get('p99')} ms",
                flush=True,
            )
        abuse = None
        if any(args.abuse):
            abuse = run_abuse(url, args.api_key, obs, args.abuse[0], args.abuse[1], max(args.requests, 1))
            print(
                f"abuse ({args.abuse[0]} idle, {args.abuse[1]} garbage clients, "
                f"{abuse['garbage_frames_per_s']} garbage frames/s): round trip median "
                f"{abuse['round_trip_ms'].get('median')} ms p99 {abuse['round_trip_ms'].get('p99')} ms",
                flush=True,
            )
    finally:
        if server_thread is not None:
            server_thread.stop()
    result = {
        "bench": "serve",
        "checkpoint": str(Path(args.checkpoint).resolve()),
        "config_name": cfg.name,
        "url": url if args.url else "in-process server on loopback",
        "device": device,
        "torch_threads": torch.get_num_threads(),
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "torch": torch.__version__,
        },
        "observation_keys": sorted(obs),
        "levels": levels,
        "error_delay_s": error_delay,
        "abuse": abuse,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
