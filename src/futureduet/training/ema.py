"""Exponential moving average of the trainable weights (optional, `--ema-decay 0.999`).

Kept in fp32 on the parameters' device, one copy per process (identical on every rank since DDP
keeps the weights identical). The EMA warms up as min(decay, (1+n)/(10+n)) so early averages are
not dominated by the random initialisation. The exported deployed model uses the EMA weights.
"""

from __future__ import annotations

import copy

import torch


class EMA:
    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = float(decay)
        self.updates = 0
        self.shadow = {n: p.detach().float().clone() for n, p in model.named_parameters() if p.requires_grad}

    def _rate(self) -> float:
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        d = self._rate()
        self.updates += 1
        pairs = [(self.shadow[n], p.detach().float()) for n, p in model.named_parameters() if n in self.shadow]
        if pairs:  # one fused call, not ~300 small lerp_ kernels per step (docs/performance.md)
            shadow, params = zip(*pairs)
            torch._foreach_lerp_(list(shadow), list(params), 1 - d)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {**self.shadow, "__updates__": torch.tensor([self.updates], dtype=torch.int64)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        state = dict(state)
        self.updates = int(state.pop("__updates__", torch.tensor([0]))[0])
        missing = sorted(set(self.shadow) - set(state))
        if missing:
            raise ValueError(f"EMA state lacks {len(missing)} parameters, e.g. {missing[:3]}")
        for n in self.shadow:
            self.shadow[n].copy_(state[n])

    @torch.no_grad()
    def copy_into(self, model: torch.nn.Module) -> torch.nn.Module:
        """A deep copy of `model` holding the EMA weights (the training model is left as it is)."""
        out = copy.deepcopy(model)
        for n, p in out.named_parameters():
            if n in self.shadow:
                p.copy_(self.shadow[n].to(p.dtype))
        return out
