"""The focal losses' gradients are finite everywhere, including a perfectly predicted map."""

import pytest
import torch

from futureduet.models.losses import focal_dice_loss, focal_tversky_loss

EDGES = {
    "empty target, saturated negative": (-30.0, 0.0),
    "empty target, saturated positive": (30.0, 0.0),
    "full target, saturated positive": (30.0, 1.0),
    "full target, saturated negative": (-30.0, 1.0),
    "empty target, zero logits": (0.0, 0.0),
    "full target, huge logits": (1e4, 1.0),
}


def _losses(logits, target, valid):
    yield "tversky", focal_tversky_loss(logits, target, valid, alpha=0.7, beta=0.3, gamma=0.75)
    yield "dice", focal_dice_loss(logits, target, valid, gamma=0.75)


@pytest.mark.parametrize("edge", list(EDGES))
def test_focal_gradients_finite_at_the_edges(edge):
    value, fill = EDGES[edge]
    for dtype in (torch.float32, torch.bfloat16):
        logits = torch.full((2, 3, 8, 8), value, dtype=dtype, requires_grad=True)
        target = torch.full((2, 3, 8, 8), fill)
        valid = torch.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
        for name, loss in _losses(logits, target, valid):
            (grad,) = torch.autograd.grad(loss, logits)
            assert torch.isfinite(loss), (edge, name, dtype)
            assert torch.isfinite(grad).all(), (edge, name, dtype)


def test_focal_perfect_map_is_a_minimum_and_imperfect_maps_still_learn():
    target = torch.zeros(1, 8, 8)
    target[0, 2:5, 2:5] = 1.0
    perfect = (target * 60 - 30).requires_grad_(True)  # +-30: sigmoid saturates to the target
    near = (target * 4 - 2).requires_grad_(True)
    valid = torch.ones(1)
    for (name, lp), (_, ln) in zip(_losses(perfect, target, valid), _losses(near, target, valid)):
        assert lp.item() < ln.item(), name
        (gp,) = torch.autograd.grad(lp, perfect)
        (gn,) = torch.autograd.grad(ln, near)
        assert torch.isfinite(gp).all() and torch.isfinite(gn).all()
        assert gn.abs().sum() > 0, name  # not clamped away where there is something to learn
        # descending the gradient lowers the loss of the imperfect map
        step = near.detach() - 10.0 * gn
        again = dict(_losses(step, target, valid))[name]
        assert again.item() < ln.item(), name
