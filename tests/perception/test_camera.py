"""Camera geometry: pixel <-> world round trips and image angle <-> world yaw, in millimetres and degrees."""

import numpy as np
import pytest

from pharmapick.perception.camera import (
    TopDownCamera,
    image_angle_to_world_yaw,
    pixel_to_world,
    table_depth_map,
    world_to_pixel,
    world_yaw_to_image_angle,
)

CAM = TopDownCamera(width=256, height=256, fovy_deg=60.0, cam_x=0.1, cam_y=-0.05, cam_z=0.9)


def tilted_extrinsics() -> np.ndarray:
    """Camera 0.8 m up, looking down and 25 deg forward, rotated 30 deg about world z."""
    a, b = np.deg2rad(180 - 25), np.deg2rad(30)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = rz @ rx
    T[:3, 3] = (0.0, -0.3, 0.8)
    return T


def test_intrinsics_match_fovy():
    f = CAM.K[1, 1]
    assert f == pytest.approx(128 / np.tan(np.deg2rad(30)), rel=1e-6)  # 221.7 px


def test_top_down_axes():
    K, T = CAM.K, CAM.T_world_cam
    c = pixel_to_world(127.5, 127.5, 0.9, K, T)
    np.testing.assert_allclose(c, [0.1, -0.05, 0.0], atol=1e-7)
    right = pixel_to_world(127.5 + 10, 127.5, 0.9, K, T) - c
    down = pixel_to_world(127.5, 127.5 + 10, 0.9, K, T) - c
    assert right[0] == pytest.approx(10 * 0.9 / K[0, 0]) and abs(right[1]) < 1e-9  # u -> +x
    assert down[1] == pytest.approx(-10 * 0.9 / K[1, 1]) and abs(down[0]) < 1e-9  # v -> -y


@pytest.mark.parametrize("T", [CAM.T_world_cam, tilted_extrinsics()])
def test_pixel_world_round_trip(T):
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 255, (100, 2))
    z = rng.uniform(0.4, 1.2, 100)
    p = pixel_to_world(uv[:, 0], uv[:, 1], z, CAM.K, T)
    uv2, z2 = world_to_pixel(p, CAM.K, T)
    np.testing.assert_allclose(uv2, uv, atol=1e-6)
    np.testing.assert_allclose(z2, z, atol=1e-9)


def test_image_angle_to_world_yaw_top_down():
    # The y flip of the 180 deg rotation about x makes image angles (towards +v) negative world yaws.
    yaw = image_angle_to_world_yaw(100, 60, np.deg2rad([0, 30, 90]), 0.85, CAM.K, CAM.T_world_cam)
    np.testing.assert_allclose(np.rad2deg(yaw), [0, -30, -90], atol=1e-6)


@pytest.mark.parametrize("T", [CAM.T_world_cam, tilted_extrinsics()])
def test_yaw_round_trip_any_extrinsics(T):
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, 50), rng.uniform(-0.1, 0.1, 50), rng.uniform(0, 0.05, 50)])
    yaw = rng.uniform(-np.pi, np.pi, 50)
    ang = world_yaw_to_image_angle(pts, yaw, CAM.K, T)
    uv, z = world_to_pixel(pts, CAM.K, T)
    back = image_angle_to_world_yaw(uv[:, 0], uv[:, 1], ang, z, CAM.K, T)
    err = np.rad2deg(np.abs((back - yaw + np.pi) % (2 * np.pi) - np.pi))
    assert err.max() < 1e-6


def test_table_depth_map_top_down_and_tilted():
    np.testing.assert_allclose(table_depth_map(CAM.K, CAM.T_world_cam, 0.0, (256, 256)), 0.9, atol=1e-6)
    T = tilted_extrinsics()
    zmap = table_depth_map(CAM.K, T, 0.02, (256, 256))
    vv, uu = np.mgrid[0:256:32, 0:256:32]
    p = pixel_to_world(uu, vv, zmap[vv, uu], CAM.K, T)
    np.testing.assert_allclose(p[..., 2], 0.02, atol=1e-6)
