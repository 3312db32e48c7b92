"""Action mapping (Eq. 3-6): world -> action -> world within 1 mm, +-1 on the border, depth offsets."""

import numpy as np
import pytest

from pharmapick.perception.action_mapping import (
    ActionMappingConfig,
    action_to_grasp,
    action_to_pixel,
    grasp_to_action,
    pixel_to_action,
)
from pharmapick.perception.camera import TopDownCamera, pixel_to_world, world_to_pixel
from pharmapick.perception.detectors import ORACLE_EXACT, Frame, OracleDetector
from pharmapick.perception.synthetic import SceneBox, default_catalogue, render_scene

from ._scenes import cut
from .test_camera import tilted_extrinsics

TABLE = 0.8
CAM = TopDownCamera(width=256, height=256, fovy_deg=60.0, cam_x=0.02, cam_y=0.01, cam_z=TABLE + 0.9)
CATALOGUE = default_catalogue()
SYMMETRIC = ActionMappingConfig(depth_range_m=0.01, depth_offset_m=0.0)  # nz = 0 aims at the measured surface


@pytest.fixture(scope="module")
def scene():
    boxes = [SceneBox(0.03, -0.02, 0.6, 2)]  # 12 x 6 x 4 cm box
    obs = render_scene(boxes, CATALOGUE, CAM, table_height=TABLE)
    frame = Frame.from_mapping(obs)
    det = OracleDetector(ORACLE_EXACT)(frame)[0]
    cands = cut(obs["rgb"], obs["depth"], det.box, table_depth=frame.table_depth())
    assert len(cands) > 4
    return obs, cands


def test_eq5_6_pixel_round_trip_and_border():
    box = np.array([100.0, 80.0, 30.0, 20.0, np.deg2rad(35)])
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (200, 2))
    np.testing.assert_allclose(pixel_to_action(action_to_pixel(a, box), box), a, atol=1e-12)
    for edge in (-1.0, 1.0):
        border = np.column_stack([np.full(50, edge), rng.uniform(-1, 1, 50)])
        local = pixel_to_action(action_to_pixel(border, box), box) * box[2:4] / 2
        np.testing.assert_allclose(np.abs(local[:, 0]), 15.0, atol=1e-9)  # exactly on the w border
        border = border[:, ::-1]
        local = pixel_to_action(action_to_pixel(border, box), box) * box[2:4] / 2
        np.testing.assert_allclose(np.abs(local[:, 1]), 10.0, atol=1e-9)
    corner = action_to_pixel(np.array([1.0, 1.0]), box)
    c, s = np.cos(box[4]), np.sin(box[4])
    np.testing.assert_allclose(corner, box[:2] + [c * 15 - s * 10, s * 15 + c * 10], atol=1e-9)


def test_world_action_world_within_1mm(scene):
    obs, cands = scene
    K, T, depth = obs["intrinsics"], obs["extrinsics"], obs["depth"]
    rng = np.random.default_rng(1)
    for k in range(len(cands)):
        box = cands.boxes[k]
        # World targets inside candidate k, on its measured surface, pressed or lifted along the ray.
        uv = action_to_pixel(rng.uniform(-0.9, 0.9, (20, 2)), box)
        d = depth[..., 0][np.rint(uv[:, 1]).astype(int), np.rint(uv[:, 0]).astype(int)]
        pts = pixel_to_world(uv[:, 0], uv[:, 1], d + rng.uniform(-0.008, 0.008, 20), K, T)
        pose = np.column_stack([pts, rng.uniform(-np.pi / 2, np.pi / 2, 20)])
        action = grasp_to_action(pose, box, depth, K, T, SYMMETRIC)
        assert np.all(np.abs(action) <= 1.0)
        back = action_to_grasp(action, box, depth, K, T, SYMMETRIC).world
        assert np.abs(back[:, :3] - pose[:, :3]).max() < 1e-3
        yaw_err = np.abs((back[:, 3] - pose[:, 3] + np.pi / 2) % np.pi - np.pi / 2)
        assert np.rad2deg(yaw_err).max() < 0.01


def test_action_world_action_round_trip(scene):
    obs, cands = scene
    K, T, depth = obs["intrinsics"], obs["extrinsics"], obs["depth"]
    a = np.random.default_rng(2).uniform(-1, 1, (len(cands), 6))
    a[:, 3:5] = 0.0  # nominal footprint (square candidates: long axis = w axis)
    world = action_to_grasp(a, cands.boxes, depth, K, T).world
    np.testing.assert_allclose(grasp_to_action(world, cands.boxes, depth, K, T), a, atol=1e-6)


def test_depth_offset_moves_along_optical_axis(scene):
    obs, cands = scene
    K, T, depth = obs["intrinsics"], obs["extrinsics"], obs["depth"]
    a = np.zeros((3, 6))
    a[:, 2] = (-1.0, 0.0, 1.0)
    world = action_to_grasp(a, cands.boxes[0], depth, K, T, SYMMETRIC).world
    centre_depth = depth[int(round(cands.boxes[0, 1])), int(round(cands.boxes[0, 0])), 0]
    np.testing.assert_allclose(world[:, 2], CAM.cam_z - centre_depth - np.array([-0.01, 0.0, 0.01]), atol=1e-6)


def test_footprint_and_yaw():
    box = np.array([128.0, 128.0, 40.0, 40.0, 0.0])
    depth = np.full((256, 256), 0.9, np.float32)
    K, T = CAM.K, CAM.T_world_cam
    a = np.array([0.0, 0.0, 0.0, 1.0, -1.0, 0.5])  # wide, short footprint turned +45 deg in the image
    g = action_to_grasp(a, box, depth, K, T)
    np.testing.assert_allclose(g.rect[2:], [30.0, 10.0, np.pi / 4], atol=1e-9)
    assert np.rad2deg(g.world[3]) == pytest.approx(-45.0, abs=1e-6)  # image +v is world -y
    a[3:5] = (-1.0, 1.0)  # now the long axis is the h axis: yaw turns by 90 deg
    assert np.rad2deg(action_to_grasp(a, box, depth, K, T).world[3]) == pytest.approx(45.0, abs=1e-6)


def test_round_trip_with_tilted_camera():
    T = tilted_extrinsics()
    depth = np.full((256, 256), 0.85, np.float32)
    box = np.array([120.0, 140.0, 40.0, 40.0, 0.4])
    a = np.random.default_rng(3).uniform(-1, 1, (50, 6))
    a[:, 3:5] = 0.0
    world = action_to_grasp(a, box, depth, CAM.K, T).world
    back = action_to_grasp(grasp_to_action(world, box, depth, CAM.K, T), box, depth, CAM.K, T).world
    assert np.abs(back - world).max() < 1e-6
    uv, _ = world_to_pixel(world[:, :3], CAM.K, T)
    np.testing.assert_allclose(uv, action_to_pixel(a, box), atol=1e-6)


def test_invalid_depth_marks_pose_invalid():
    depth = np.full((64, 64), np.nan, np.float32)
    g = action_to_grasp(np.zeros(6), np.array([32.0, 32.0, 10.0, 10.0, 0.0]), depth, CAM.K, CAM.T_world_cam)
    assert not g.valid


def test_depth_offset_makes_the_range_one_sided():
    """depth_offset_m = depth_range_m: nz in [-1, 1] aims between the measured surface and 2 cm below it."""
    from pharmapick.perception.action_mapping import ActionMappingConfig, action_to_grasp, grasp_to_action
    from pharmapick.perception.camera import TopDownCamera

    cam = TopDownCamera(width=64, height=64, fovy_deg=60.0, cam_z=0.9)
    depth = np.full((64, 64), 0.9, np.float32)
    box = np.array([32.0, 32.0, 20.0, 10.0, 0.0])
    cfg = ActionMappingConfig(depth_range_m=0.01, depth_offset_m=0.01)
    for nz, below in ((-1.0, 0.0), (0.0, 0.01), (1.0, 0.02)):
        a = np.array([0.0, 0.0, nz, 0.0, 0.0, 0.0])
        g = action_to_grasp(a, box, depth, cam.K, cam.T_world_cam, cfg)
        assert abs((0.0 - below) - g.world[2]) < 1e-6  # table plane at z = 0, camera looks down
        back = grasp_to_action(g.world, box, depth, cam.K, cam.T_world_cam, cfg)
        assert abs(back[2] - nz) < 1e-6
