"""`futureduet serve --checkpoint DIR [--host 127.0.0.1] [--port 8000] [--api-key KEY]`.

Loads a checkpoint into a `Policy`, then serves one policy session per websocket connection
(openpi protocol; see serving/server.py). Binds to loopback by default: pass `--host 0.0.0.0`
(ideally with `--api-key`) to accept other machines. Stops cleanly on SIGTERM / Ctrl-C.
Prints `serving on ws://HOST:PORT` once ready (with `--port 0` the OS picks the port).
Every option is checked before the checkpoint loads: a bad value (a non-positive limit, an empty
`--api-key`, a device this machine does not have) exits 2 with a one-line message.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys

from futureduet.serving.server import DEFAULT_MAX_MESSAGE_BYTES, PolicyServer, ServerConfig

_LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")

log = logging.getLogger("futureduet.serving")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="futureduet serve", description="openpi-compatible FutureDuet policy server"
    )
    p.add_argument("--checkpoint", required=True, help="checkpoint directory written by save_pretrained")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default: loopback only)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0: any free port)")
    p.add_argument(
        "--api-key",
        default=os.environ.get("FUTUREDUET_API_KEY"),
        help="require 'Authorization: Api-Key KEY' (default: $FUTUREDUET_API_KEY, else no key)",
    )
    p.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu)")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default 1 on CPU: small models run far faster without thread contention)",
    )
    p.add_argument("--num-steps", type=int, default=None, help="flow steps (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="seed of each session's noise generator")
    p.add_argument("--compile", action="store_true",
                   help="torch.compile (inductor) the per-Euler-step pass: the first query pays ~1 min "
                        "(tiny, CPU), later ones are ~2x faster; agrees with eager within ~1e-6, not bitwise")
    p.add_argument(
        "--any-image-size",
        action="store_true",
        help="accept any image size and resize (default: exact sizes)",
    )
    defaults = ServerConfig()
    p.add_argument("--max-message-mb", type=float, default=DEFAULT_MAX_MESSAGE_BYTES / 2**20,
                   help="larger frames close that connection with 1009")
    p.add_argument("--max-clients", type=int, default=defaults.max_clients,
                   help="further handshakes get HTTP 503 with Retry-After")
    p.add_argument("--infer-workers", type=int, default=1, help="inference threads shared by all clients")
    p.add_argument("--max-prompt-chars", type=int, default=None,
                   help="longer prompts get an error frame (default 2000)")
    p.add_argument("--idle-timeout", type=float, default=defaults.idle_timeout_s,
                   help="close a connection that sends no frame for this many seconds")
    p.add_argument("--handshake-timeout", type=float, default=defaults.handshake_timeout_s,
                   help="seconds a new connection has to finish the websocket handshake")
    p.add_argument("--error-delay", type=float, default=defaults.error_delay_s,
                   help="seconds before reading the next frame after an error frame, doubling per "
                        "consecutive error up to 1 s (0: off)")
    p.add_argument("--no-verify", action="store_true",
                   help="skip the sha256 check of the weight files (very large checkpoints load faster)")
    p.add_argument("--log-level", default="INFO", type=str.upper, choices=_LOG_LEVELS)
    return p


def check_args(args: argparse.Namespace) -> ServerConfig:
    """The server config from the options; `ValueError` naming the first bad option."""
    for name in ("threads", "num_steps", "max_prompt_chars"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.api_key is not None and not args.api_key.strip():
        raise ValueError("--api-key is empty (an empty key would turn authentication off; "
                         "leave the option and $FUTUREDUET_API_KEY unset to serve without a key)")
    if not (math.isfinite(args.max_message_mb) and args.max_message_mb > 0):
        raise ValueError(f"--max-message-mb must be a positive number, got {args.max_message_mb}")
    options = {"port": "--port", "max_clients": "--max-clients", "infer_workers": "--infer-workers",
               "idle_timeout_s": "--idle-timeout", "handshake_timeout_s": "--handshake-timeout",
               "error_delay_s": "--error-delay",
               "max_message_bytes": "--max-message-mb"}
    try:
        return ServerConfig(
            host=args.host,
            port=args.port,
            api_key=args.api_key,
            max_message_bytes=max(1, int(args.max_message_mb * 2**20)),
            max_clients=args.max_clients,
            infer_workers=args.infer_workers,
            idle_timeout_s=args.idle_timeout,
            handshake_timeout_s=args.handshake_timeout,
            error_delay_s=args.error_delay,
        ).validate()
    except ValueError as e:
        field = str(e).split(" ", 1)[0]
        raise ValueError(f"{options.get(field, field)} {str(e).split(' ', 1)[1]}") from None


def check_device(name: str | None) -> None:
    """`ValueError` when `name` is not a torch device or this machine has no such device."""
    if name is None:
        return
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise ValueError(f"--device {name}: not a torch device (e.g. cpu, cuda, cuda:1, mps)") from None
    try:
        torch.empty(1, device=device)
    except (AssertionError, RuntimeError) as e:  # torch asserts when built without CUDA
        reason = (str(e).splitlines() or [type(e).__name__])[0]
        raise ValueError(f"--device {name}: not available on this machine ({reason})") from None


def load_policy(args: argparse.Namespace):
    import torch

    from futureduet.policy import Policy
    from futureduet.policy.spec import MAX_PROMPT_CHARS

    policy = Policy.from_pretrained(
        args.checkpoint,
        device=args.device,
        num_steps=args.num_steps,
        seed=args.seed,
        any_image_size=args.any_image_size,
        max_prompt_chars=args.max_prompt_chars or MAX_PROMPT_CHARS,
        verify=not args.no_verify,
        compile=args.compile,
    )
    threads = args.threads
    if threads is None and policy._s.device.type == "cpu":
        threads = 1
    if threads:
        torch.set_num_threads(int(threads))
    return policy


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("websockets").setLevel(logging.WARNING)
    if not os.path.isdir(args.checkpoint):
        print(f"futureduet serve: checkpoint directory not found: {args.checkpoint}", file=sys.stderr)
        return 2
    try:
        config = check_args(args)
        check_device(args.device)
    except ValueError as e:
        print(f"futureduet serve: {e}", file=sys.stderr)
        return 2
    if args.host not in ("127.0.0.1", "localhost", "::1") and not args.api_key:
        log.warning(
            "binding to %s without --api-key: any machine that reaches this port can use the policy",
            args.host,
        )
    try:
        policy = load_policy(args)
    except (FileNotFoundError, ValueError) as e:
        print(f"futureduet serve: cannot load {args.checkpoint}: {e}", file=sys.stderr)
        return 2
    server = PolicyServer(policy.new_session, policy.metadata, config)

    import asyncio
    import threading

    def announce() -> None:
        server.ready.wait()
        if server.port is not None:
            print(f"serving on ws://{args.host}:{server.port}", flush=True)

    threading.Thread(target=announce, daemon=True).start()
    try:
        asyncio.run(server.serve(handle_signals=True))
    except OSError as e:  # port in use, bad host
        print(f"futureduet serve: cannot listen on {args.host}:{args.port}: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
