"""Neighbour-safe grasps: candidates follow the requested pack's visible face and grasps that miss it move onto it."""

import cv2
import numpy as np
import pytest
import torch

from pharmapick.perception.action_mapping import ActionMappingConfig, action_to_grasp, snap_to_face

from ._scenes import CAMERA, TABLE_DEPTH, cut, distance_to_rect_sides, draw_rects

LEFT = (100.0, 128.0, 60.0, 40.0, 0.0)  # two packs of the same height touching along x = 130
RIGHT = (160.0, 128.0, 60.0, 40.0, 0.0)


def _face(rows: slice, cols: slice, shape=(64, 64)) -> np.ndarray:
    face = np.zeros(shape, bool)
    face[rows, cols] = True
    return face


def test_a_pixel_off_the_face_moves_to_the_nearest_one_margin_inside():
    face = _face(slice(10, 30), slice(10, 50))  # 20 x 40 px
    uv = np.array([[5.0, 20.0], [30.0, 15.0], [30.0, 40.0]])
    out = snap_to_face(uv, face, margin_px=4.0)
    # column 10 + k is k + 1 px from the nearest outside pixel (column 9): k >= 3 is 4 px inside
    np.testing.assert_array_equal(out[0], [13.0, 20.0])
    np.testing.assert_array_equal(out[1], [30.0, 15.0])  # on the face: where the policy put it
    np.testing.assert_array_equal(out[2], [30.0, 26.0])  # below: rows 10..29, 4 px inside is row 26
    np.testing.assert_array_equal(snap_to_face(uv, np.zeros((64, 64), bool), 4.0), uv)  # no face known


def test_a_face_thinner_than_the_margin_takes_its_most_interior_pixels():
    face = _face(slice(20, 23), slice(10, 50))  # a 3 px sliver: its middle row is 2 px inside
    out = snap_to_face(np.array([30.0, 5.0]), face, margin_px=6.0)
    np.testing.assert_array_equal(out, [30.0, 21.0])


def test_candidates_follow_the_visible_face_not_the_merged_outline():
    scene = draw_rects([LEFT, RIGHT], [0.03, 0.03])
    box = np.array(LEFT)
    merged = cut(scene["rgb"], scene["depth"], box, table_depth=TABLE_DEPTH)
    face = scene["segmentation"][..., 0] == 1
    own = cut(scene["rgb"], scene["depth"], box, table_depth=TABLE_DEPTH, face=face)
    # the height mask inside the grown detection also takes the touching pack's strip: points reach past x = 130
    assert merged.points[:, 0].max() > 133.0
    assert np.abs(distance_to_rect_sides(own.points, LEFT).min(axis=1)).max() < 1.5  # every point on LEFT's edge
    assert own.points[:, 0].max() < 131.0


def test_the_mapped_grasp_lands_on_the_visible_face():
    scene = draw_rects([LEFT, RIGHT], [0.03, 0.03])
    depth = scene["depth"][..., 0]
    face = scene["segmentation"][..., 0] == 1
    box = np.array([140.0, 128.0, 40.0, 40.0, 0.0])  # a candidate straddling both packs
    a = np.zeros((5, 6))
    a[:, 0] = [-1.0, -0.75, 0.25, 0.5, 1.0]  # x = 120, 125 (on LEFT), 145, 150, 160 (on RIGHT)
    plain = action_to_grasp(a, box, depth, CAMERA.K, CAMERA.T_world_cam).rect[:, :2]
    snap = ActionMappingConfig(snap_to_face=True)
    safe = action_to_grasp(a, box, depth, CAMERA.K, CAMERA.T_world_cam, snap, face=face).rect[:, :2]
    on_face = face[np.rint(safe[:, 1]).astype(int), np.rint(safe[:, 0]).astype(int)]
    assert on_face.all() and not face[np.rint(plain[:, 1]).astype(int), np.rint(plain[:, 0]).astype(int)].all()
    np.testing.assert_array_equal(safe[:2], plain[:2])  # the two grasps on LEFT are kept
    margin_px = 0.008 * CAMERA.K[0, 0] / (TABLE_DEPTH - 0.03)
    assert (130.0 - safe[2:, 0] >= margin_px - 0.5).all()  # the others moved >= 8 mm inside LEFT's edge at x = 130
    off = action_to_grasp(a, box, depth, CAMERA.K, CAMERA.T_world_cam, face=face)  # the default: not moved
    np.testing.assert_array_equal(off.rect, action_to_grasp(a, box, depth, CAMERA.K, CAMERA.T_world_cam).rect)


@pytest.mark.parametrize("scene", ["clutter"])
def test_with_snapping_every_random_grasp_in_clutter_lands_on_the_requested_packs_visible_face(scene):
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.perception.config import DetectorConfig, PerceptionConfig

    exact = DetectorConfig(centre_px=0.0, scale=0.0, angle_deg=0.0, miss_prob=0.0)
    env = make_perception_env(scene, "gantry", seed=3, perception=PerceptionConfig(detector=exact, snap_to_face=True))
    rng = np.random.default_rng(0)
    try:
        landed = tried = 0
        for _ in range(12):
            td = env.reset()
            if not bool(td["perception_ok"]):
                continue
            face = td["target_face"].numpy()
            seg = td["segmentation"][..., 0].numpy()
            assert np.unique(seg[face]).tolist() == [int(td["target_slot"]) + 1]  # the requested pack's pixels
            td["action"] = torch.as_tensor(rng.uniform(-1, 1, 6), dtype=torch.float32)
            nxt = env.step(td)["next"]
            u, v = np.rint(nxt["grasp_rect"][:2].numpy()).astype(int)
            tried += 1
            landed += bool(face[v, u])
        assert tried >= 8 and landed == tried
    finally:
        env.close()


def test_in_clutter_the_candidates_lie_on_the_requested_packs_visible_face():
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.perception.config import PerceptionConfig

    env = make_perception_env("clutter", "gantry", seed=5, perception=PerceptionConfig())
    try:
        checked = 0
        for _ in range(10):
            td = env.reset()
            if not bool(td["perception_ok"]):
                continue
            face = td["target_face"].numpy()
            boxes = td["candidate_boxes"][td["candidate_mask"]].numpy()
            # each candidate's boundary point sits 3/8 of its side behind its centre, against the inward normal
            points = boxes[:, :2] - 0.375 * boxes[:, 2:3] * np.stack([np.cos(boxes[:, 4]), np.sin(boxes[:, 4])], 1)
            off_face = cv2.distanceTransform((~face).astype(np.uint8), cv2.DIST_L2, 5)  # px to the face
            u, v = np.clip(np.rint(points).astype(int), 0, face.shape[0] - 1).T
            # on the face's own edge; the height mask's outline puts half of them on neighbours (up to 10 px off)
            assert off_face[v, u].max() <= 1.5
            checked += 1
        assert checked >= 7
    finally:
        env.close()
