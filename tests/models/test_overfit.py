"""A tiny FutureDuet overfits one fixed batch (fixed noise draws): the loss falls by 10x."""

import pytest
import torch

import futureduet as fd


@pytest.mark.slow
def test_tiny_overfits_one_batch():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    model = cfg.create_model()
    batch = cfg.fake_batch(1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)  # 3e-3 can saturate the DPT heads' sigmoids
    first = None
    for _ in range(150):
        losses = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
        opt.zero_grad()
        losses["total"].backward()
        opt.step()
        first = first if first is not None else float(losses["total"].detach())
    final = float(model.compute_loss(batch, generator=torch.Generator().manual_seed(0))["total"].detach())
    assert final < first / 10, (first, final)
