"""Window indices and validity masks at episode boundaries, derived from the config."""

import dataclasses

import numpy as np

import futureduet
from futureduet.data.windows import WindowSpec, sample_index


def test_paper_window_is_fastwam():
    cfg = futureduet.get_config("paper-robotwin")
    s = WindowSpec.from_config(cfg)
    assert cfg.num_raw_frames == 33 and s.horizon == 32
    assert s.video_offsets == tuple(range(0, 33, 4)) and s.num_latent_frames == 3
    assert s.future_offsets == (16, 32) and len(s.teacher_offsets) == cfg.wrist.teacher.frames_per_clip


def test_masks_at_episode_end():
    cfg = futureduet.get_config("tiny")  # H=16, stride 2 -> 9 video frames -> 3 latent frames
    s = WindowSpec.from_config(cfg)
    L = 30
    idx, valid = s.actions(0, L)
    assert valid.all() and (idx == np.arange(16)).all()
    idx, valid = s.actions(L - 1, L)  # last frame: one real action, the rest padded with it
    assert valid.tolist() == [True] + [False] * 15 and (idx == L - 1).all()
    assert s.latent_valid(L - 1 - 16, L).tolist() == [True, True, True]
    assert s.latent_valid(L - 16, L).tolist() == [True, True, False]  # last latent frame needs t+16
    assert s.latent_valid(L - 8, L).tolist() == [True, False, False]
    fi, fv = s.future(L - 10, L)  # delta_k = (8, 16)
    assert fi.tolist() == [L - 2, L - 1] and fv.tolist() == [True, False]
    ci, cv = s.teacher_clip(L - 7, L)  # clip frames t+2..t+16, tubelets of 2, 4 tokens per tubelet
    assert ci.max() == L - 1
    assert cv.reshape(4, 4).all(1).tolist() == [True, False, False, False]
    assert s.wrist_history_indices(1).tolist() == [0, 0, 0, 1]


def test_sample_index_covers_every_start():
    si = sample_index({3: 4, 1: 2})
    assert si.tolist() == [[1, 0], [1, 1], [3, 0], [3, 1], [3, 2], [3, 3]]


def test_sampled_offsets_draw_every_folded_video_frame():
    cfg = futureduet.get_config("tiny")  # stride 2, 4 video frames per latent frame
    assert cfg.aux.offset_sampling == "sampled"  # the paper's behaviour is the default
    s = WindowSpec.from_config(cfg)
    assert s.future_choices == ((2, 4, 6, 8), (10, 12, 14, 16)) and s.samples_offsets
    rng = np.random.default_rng(0)
    draws = np.stack([s.draw_future_offsets(rng) for _ in range(400)])
    assert set(draws[:, 0]) == {2, 4, 6, 8} and set(draws[:, 1]) == {10, 12, 14, 16}
    assert s.raw_span(5)[1] == 5 + 16  # no draw reads past the window
    fi, fv = s.future(30 - 12, 30, np.array([6, 12]))
    assert fi.tolist() == [24, 29] and fv.tolist() == [True, False]  # t+12 = 30 is past the end


def test_fixed_offsets_switch():
    cfg = futureduet.get_config("tiny")
    cfg = cfg.replace(aux=dataclasses.replace(cfg.aux, offset_sampling="fixed")).validate()
    s = WindowSpec.from_config(cfg)
    assert s.future_choices == ((8,), (16,)) and not s.samples_offsets
    assert s.draw_future_offsets(np.random.default_rng(0)).tolist() == [8, 16] == list(cfg.future_offsets)
