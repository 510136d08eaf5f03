"""The first-frame-causal MoT mask, and the two-phase pass against a single masked pass."""

import torch
import torch.nn.functional as F

import futureduet as fd
from futureduet.models.mot import cross_kv, expert_finish, expert_qkv, full_joint_mask, joint_mask, modulation


def _preds(model, batch):
    return model.training_predictions(batch, generator=torch.Generator().manual_seed(3))


def test_future_video_does_not_change_actions_and_actions_do_not_change_video():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    model = cfg.create_model().eval()
    batch = cfg.fake_batch(2)
    base = _preds(model, batch)
    changed = dict(batch)
    lat = batch["video_latents"].clone()
    lat[:, :, 1:] = torch.randn_like(lat[:, :, 1:]) * 3
    changed["video_latents"] = lat
    other = _preds(model, changed)
    assert torch.allclose(base["action_pred"], other["action_pred"], atol=1e-6)
    assert not torch.allclose(base["video_pred"], other["video_pred"], atol=1e-3)
    moved = dict(batch, actions=batch["actions"] + 5.0)
    third = _preds(model, moved)
    assert torch.allclose(base["video_pred"], third["video_pred"], atol=1e-6)
    assert not torch.allclose(base["action_pred"], third["action_pred"], atol=1e-3)


def test_context_frame_changes_actions():
    torch.manual_seed(0)
    cfg = fd.get_config("fastwam-tiny")
    model = cfg.create_model().eval()
    batch = cfg.fake_batch(1)
    base = _preds(model, batch)["action_pred"]
    lat = batch["video_latents"].clone()
    lat[:, :, 0] += 2.0
    assert not torch.allclose(base, _preds(model, dict(batch, video_latents=lat))["action_pred"], atol=1e-4)


def test_mask_layout():
    m = full_joint_mask(2, 3, 2)
    c, f, a = slice(0, 2), slice(2, 5), slice(5, 7)
    assert m[c, c].all() and not m[c, f].any() and not m[c, a].any()
    assert m[f, c].all() and m[f, f].all() and not m[f, a].any()
    assert m[a, c].all() and not m[a, f].any() and m[a, a].all()
    assert torch.equal(joint_mask(2, 3, 2), m[2:])


def test_two_phase_pass_equals_one_masked_attention_call_over_all_tokens():
    torch.manual_seed(0)
    cfg = fd.get_config("tiny")
    model = cfg.create_model().eval()
    batch = cfg.fake_batch(2)
    gen = torch.Generator().manual_seed(3)
    ref = model.training_predictions(batch, generator=gen)

    # Reference: every block runs [C; F; A] in ONE masked attention call (no prefill).
    gen = torch.Generator().manual_seed(3)
    lat = batch["video_latents"]
    b = lat.shape[0]
    sig_v = model.schedule.sample_sigma(b, gen, "cpu")
    sig_a = model.schedule.sample_sigma(b, gen, "cpu")
    noise_v = torch.randn(lat[:, :, 1:].shape, generator=gen)
    noise_a = torch.randn(batch["actions"].shape, generator=gen)
    fut = (1 - sig_v.view(-1, 1, 1, 1, 1)) * lat[:, :, 1:] + sig_v.view(-1, 1, 1, 1, 1) * noise_v
    act = (1 - sig_a.view(-1, 1, 1)) * batch["actions"] + sig_a.view(-1, 1, 1) * noise_a
    vd, ad = model.video_dit, model.action_dit
    text_ctx = model._text_context(batch["text_embeds"], batch["text_mask"], batch["state"])
    _, _, h_m = model._prefill(lat[:, :, :1], text_ctx)  # only for C_duet, exactly as the model
    _, _, c_duet, _ = model._states(h_m, batch["wrist_images"])
    act_kv = model._action_context(text_ctx, c_duet, h_m)
    xv = vd.patchify(torch.cat([lat[:, :, :1], fut], 2))
    n_ctx = cfg.tokens_per_latent_frame
    ts = torch.cat([torch.zeros(b, n_ctx), model.schedule.timesteps(sig_v)[:, None].expand(-1, xv.shape[1] - n_ctx)], 1)
    v_temb, v_proj = vd.time(ts, xv.dtype)
    v_rope = vd.rope(lat.shape, None)
    a_temb, a_proj = ad.time(model.schedule.timesteps(sig_a), xv.dtype)
    xa = ad.embed(act)
    text_v = vd.text(text_ctx)
    mask = full_joint_mask(n_ctx, xv.shape[1] - n_ctx, xa.shape[1])
    for i in range(vd.num_layers):
        vb, ab = vd.blocks[i], ad.blocks[i]
        mv, ma = modulation(vb, v_proj), modulation(ab, a_proj)
        qv, kv, vv = expert_qkv(vb, xv, mv, v_rope)
        qa, ka, va = expert_qkv(ab, xa, ma, ad.rope(xa.shape[1]))
        out = F.scaled_dot_product_attention(torch.cat([qv, qa], 2), torch.cat([kv, ka], 2), torch.cat([vv, va], 2),
                                             attn_mask=mask)
        xv = expert_finish(vb, xv, out[:, :, : xv.shape[1]], mv, cross_kv(vb, text_v))
        xa = expert_finish(ab, xa, out[:, :, xv.shape[1]:], ma, act_kv[i])
    a_pred = ad.head(xa, a_temb)
    v_pred = vd.head(xv[:, n_ctx:], v_temb[:, n_ctx:], lat.shape[2] - 1, cfg.latent_size)
    assert torch.allclose(a_pred, ref["action_pred"], atol=1e-5)
    assert torch.allclose(v_pred, ref["video_pred"], atol=1e-5)
