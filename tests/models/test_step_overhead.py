"""The per-step overhead removed for issue 10 (docs/performance.md) leaves every number as it was:
each cached or shortcut piece is checked bit for bit against the code it replaced."""

import torch
import torch.nn.functional as F

import futureduet as fd
from futureduet.models import dpt_decoder
from futureduet.models.mot import apply_rotary, joint_mask


def _rotary_before(x, cos, sin):  # the implementation before issue 10 (two strided writes)
    x1, x2 = x.unflatten(-1, (-1, 2)).unbind(-1)
    c, s = cos[..., 0::2], sin[..., 1::2]
    out = torch.empty_like(x)
    out[..., 0::2] = x1 * c - x2 * s
    out[..., 1::2] = x1 * s + x2 * c
    return out.type_as(x)


def _mask_before(n_ctx, n_fut, n_act):
    m = torch.zeros(n_fut + n_act, n_ctx + n_fut + n_act, dtype=torch.bool)
    m[:n_fut, : n_ctx + n_fut] = True
    m[n_fut:, :n_ctx] = True
    m[n_fut:, n_ctx + n_fut :] = True
    return m


def test_rotary_is_bitwise_the_strided_version_forward_and_backward():
    torch.manual_seed(0)
    model = fd.get_config("tiny").create_model()
    tables = [model.video_dit.rope((2, 48, 3, 16, 16), "cpu"), model.action_dit.rope(16)]
    for cos, sin in tables:
        x = torch.randn(2, cos.shape[1], 4, 32, requires_grad=True)
        g = torch.randn(2, cos.shape[1], 4, 32)
        new = apply_rotary(x, cos, sin)
        (gn,) = torch.autograd.grad(new, x, g)
        old = _rotary_before(x, cos, sin)
        (go,) = torch.autograd.grad(old, x, g)
        assert torch.equal(new, old) and torch.equal(gn, go)
        xb = x.detach().bfloat16()
        assert torch.equal(apply_rotary(xb, cos, sin), _rotary_before(xb, cos, sin))


def test_joint_mask_is_built_once_and_equals_a_fresh_one():
    a = joint_mask(64, 128, 16, torch.device("cpu"))
    assert joint_mask(64, 128, 16, "cpu") is a  # one tensor for every block and step
    assert torch.equal(a, _mask_before(64, 128, 16))
    assert torch.equal(joint_mask(2, 3, 1), _mask_before(2, 3, 1))


def test_video_rope_tables_are_cached_per_shape_and_follow_a_dtype_change():
    model = fd.get_config("tiny").create_model()
    vd = model.video_dit
    shape = (2, 48, 3, 16, 16)
    first = vd.rope(shape, "cpu")
    assert vd.rope((5, *shape[1:]), "cpu") is first  # the batch size does not matter
    fresh = vd.wan.rope(torch.empty(shape, device="meta"))
    assert all(torch.equal(a, b) for a, b in zip(first, fresh))
    other = vd.rope((2, 48, 1, 16, 16), "cpu")
    assert other[0].shape[1] == 64 and first[0].shape[1] == 192
    model.to(torch.float64)  # new buffers: new tables, not the cached float32 ones
    assert vd.rope(shape, "cpu")[0].dtype == vd.wan.rope.freqs_cos.dtype


def test_same_size_resize_is_the_identity_of_interpolate():
    x = torch.randn(4, 8, 32, 32, requires_grad=True)
    assert dpt_decoder._resize(x, (32, 32)) is x
    ref = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False)
    assert torch.equal(ref, x)
    (g,) = torch.autograd.grad(ref, x, torch.randn_like(x) * 3)
    assert torch.equal(dpt_decoder._resize(x.detach(), (64, 64)),
                       F.interpolate(x.detach(), size=(64, 64), mode="bilinear", align_corners=False))
    assert g.shape == x.shape


def test_training_losses_and_gradients_are_unchanged_by_the_caches():
    """Two steps of the tiny model with warm caches give the same bits as a cold model's first step."""
    cfg = fd.get_config("tiny")
    batch = cfg.fake_batch(2, seed=1)

    def losses_and_grads(model):
        out = model.compute_loss(batch, generator=torch.Generator().manual_seed(5))
        out["total"].backward()
        return {k: v.detach() for k, v in out.items()}, [p.grad.clone() for p in model.parameters() if p.grad is not None]

    torch.manual_seed(0)
    cold = cfg.create_model()
    torch.manual_seed(0)
    warm = cfg.create_model()
    losses_and_grads(warm)  # fills the rope and mask caches
    warm.zero_grad(set_to_none=True)
    la, ga = losses_and_grads(cold)
    lb, gb = losses_and_grads(warm)
    assert all(torch.equal(la[k], lb[k]) for k in la)
    assert all(torch.equal(a, b) for a, b in zip(ga, gb))
