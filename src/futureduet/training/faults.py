"""Faults a long run must survive or explain: non-finite losses, GPU out-of-memory, Ctrl-C."""

from __future__ import annotations

import math
import signal

import torch

MEMORY_SWITCHES = """\
GPU out of memory. Switches that reduce training memory, roughly in order of cost:
  --mixed-precision bf16              bf16 autocast (the default on CUDA GPUs that support it)
  --gradient-checkpointing            recompute each joint block in backward (~30% slower, much less activation memory)
  --batch-size N --grad-accum K       smaller per-device batches, same effective batch
  accelerate launch --config_file configs/accelerate/deepspeed_zero2.yaml ...
                                      shard optimizer state (ZeRO-1) and gradients (ZeRO-2) across GPUs
  accelerate launch --config_file configs/accelerate/fsdp.yaml ...
                                      shard parameters too (FULL_SHARD); also works on 1 GPU with CPU offload
  --model.wrist.history / --model.horizon / --model.main-image-size
                                      fewer tokens (changes the model: rebuild the cache)
See docs/training.md, "Memory"."""


class NonFiniteLoss(RuntimeError):
    pass


class BadStepGuard:
    """Skips a step whose loss terms or gradient norm are not finite and names them; raises after
    `max_bad` consecutive bad steps so the run stops with its last good checkpoint on disk.

    A step is judged once (`record`), whatever made it bad: judging the losses and then the gradient
    norm separately reset the streak on the finite losses, so a run with NaN gradients never stopped."""

    def __init__(self, max_bad: int, consecutive: int = 0, total: int = 0):
        self.max_bad = max_bad
        self.consecutive = consecutive
        self.total = total  # skipped steps over the whole run (kept across --resume)
        self.last_message = ""

    @staticmethod
    def non_finite(values: dict[str, float]) -> dict[str, float]:
        """The entries of `values` (plain floats) that are NaN or infinite."""
        return {k: v for k, v in values.items() if not math.isfinite(v)}

    def record(self, step: int, bad: dict[str, float]) -> bool:
        """Judge step `step` from everything found non-finite in it; True when it may be applied."""
        if not bad:
            self.consecutive = 0
            return True
        self.consecutive += 1
        self.total += 1
        what = "gradient" if set(bad) == {"grad_norm"} else "loss"
        msg = (f"step {step}: non-finite {what} in {', '.join(f'{k}={v}' for k, v in bad.items())}; "
               f"step skipped ({self.consecutive}/{self.max_bad} consecutive, {self.total} in total)")
        if self.consecutive >= self.max_bad:
            raise NonFiniteLoss(msg + f". Stopping: {self.max_bad} bad steps in a row; the last good checkpoint "
                                "is kept. Try a lower --lr, --grad-clip, or --mixed-precision no.")
        self.last_message = msg
        return False

    def check(self, step: int, losses: dict[str, float]) -> bool:
        """`record` for a step whose only figures are `losses`."""
        return self.record(step, self.non_finite(losses))


def is_oom(e: BaseException) -> bool:
    return isinstance(e, torch.OutOfMemoryError) or "out of memory" in str(e).lower()


class StopRequest:
    """SIGINT/SIGTERM set a flag the loop checks between steps, so the step in progress finishes
    and a checkpoint is written before exiting. A second Ctrl-C exits at once."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread (e.g. called from a test thread)
                pass
        return self

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False
