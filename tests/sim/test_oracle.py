"""Oracle masks are non-empty where the object is visible; skeleton maps cover the links."""

import numpy as np

from futureduet.sim import oracle


def test_masks_are_non_empty_on_frames_where_the_object_is_visible(quick_demos):
    root, _ = quick_demos
    index = oracle.read_index(root)
    assert len(index["episodes"]) == 4
    for ep, row in index["episodes"].items():
        rec = oracle.load_episode(root, int(ep))
        masks = rec["masks"]
        assert masks.dtype == np.uint8 and masks.shape[1:] == (2, 64, 64)
        assert masks.shape[0] == row["length"]
        # Every mw-quick object is in view of the main camera for the whole episode.
        assert (masks[:, 0].reshape(len(masks), -1).sum(1) > 0).all(), row["task"]
        if not rec["mask_valid"][1]:
            assert masks[:, 1].sum() == 0


def test_skeleton_maps_cover_projected_links(quick_demos):
    root, _ = quick_demos
    rec = oracle.load_episode(root, 0)
    maps = oracle.episode_skeleton_maps(rec)
    t, h, w = len(rec["masks"]), 64, 64
    assert maps.shape == (t, 1, h, w) and 0.0 <= maps.min() and maps.max() <= 1.0
    uv, front = oracle.projected_links(rec["link_positions"], rec["intrinsics"], rec["extrinsics"])
    inside = front & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)
    # The main view is framed on the workspace (sim/metaworld_env.py MAIN_VIEW): the arm's base links
    # leave the image, the hand and both finger pads (the last three links) never do.
    assert inside[:, -3:].all() and inside.mean() > 0.25
    cols, rows = np.floor(uv[..., 0]).astype(int), np.floor(uv[..., 1]).astype(int)
    ti, li = np.nonzero(inside)
    assert (maps[ti, 0, rows[ti, li], cols[ti, li]] > 0.5).all()


def test_skeleton_maps_rescale_to_other_resolutions(quick_demos):
    root, _ = quick_demos
    rec = oracle.load_episode(root, 1)
    small = oracle.episode_skeleton_maps(rec, 32, 32)
    assert small.shape[2:] == (32, 32) and small.sum() > 0


def test_hand_projects_onto_the_segmented_gripper(quick_demos):
    """Camera matrices agree with the renderer: the projected hand lands near robot pixels."""
    root, _ = quick_demos
    rec = oracle.load_episode(root, 0)
    names = list(rec["link_names"])
    uv, _ = oracle.projected_links(rec["link_positions"], rec["intrinsics"], rec["extrinsics"])
    hand = uv[0, names.index("hand")]
    skel = oracle.episode_skeleton_maps(rec)[0, 0]
    assert skel[int(hand[1]), int(hand[0])] > 0.5
