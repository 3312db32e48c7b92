"""Pinhole camera geometry: pixels + z-depth <-> world points, image angles <-> world yaw (paper Eq. 3-4).

Conventions (the simulation's data contract):

* Image: origin top-left, ``u`` to the right, ``v`` down, pixel centres at integer coordinates.
* ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels; ``depth`` is the z-depth along the optical axis.
* ``T_world_cam`` (4x4) maps camera-frame points in the OpenCV convention (x right, y down, z forward) to
  world coordinates.
* An image-plane angle is measured from the ``+u`` axis towards ``+v`` (OpenCV ``minAreaRect``/``boxPoints``
  orientation); a world yaw is measured about world ``+z`` from world ``+x``.

Eq. 3 (pixel -> camera) is the pinhole back-projection ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``;
Eq. 4 (camera -> robot/world) is the homogeneous transform ``p_w = R p_c + t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TopDownCamera",
    "image_angle_to_world_yaw",
    "pixel_to_world",
    "table_depth_map",
    "world_to_pixel",
    "world_yaw_to_image_angle",
    "wrap_angle",
]


def wrap_angle(angle: np.ndarray | float, period: float = 2 * np.pi) -> np.ndarray:
    """Wrap angles into ``[-period/2, period/2)`` (use ``period=pi`` for rectangles)."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + period / 2) % period - period / 2


def pixel_to_world(
    u: np.ndarray | float,
    v: np.ndarray | float,
    depth: np.ndarray | float,
    K: np.ndarray,
    T_world_cam: np.ndarray,
) -> np.ndarray:
    """Back-project pixels with z-depth (metres) to world points; broadcasts, returns ``[..., 3]`` float64."""
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    u, v, z = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64), np.asarray(depth, np.float64))
    x_c = (u - K[0, 2]) * z / K[0, 0]
    y_c = (v - K[1, 2]) * z / K[1, 1]
    p_cam = np.stack([x_c, y_c, z], axis=-1)
    return p_cam @ T[:3, :3].T + T[:3, 3]


def world_to_pixel(points: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points ``[..., 3]`` to pixels ``[..., 2]`` (u, v) and their z-depth ``[...]``."""
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    p_cam = (p - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row-vector form
    z = p_cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * p_cam[..., 0] / z + K[0, 2]
        v = K[1, 1] * p_cam[..., 1] / z + K[1, 2]
    return np.stack([u, v], axis=-1), z


def image_angle_to_world_yaw(
    u: np.ndarray | float,
    v: np.ndarray | float,
    angle: np.ndarray | float,
    depth: np.ndarray | float,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    step_px: float = 8.0,
) -> np.ndarray:
    """World yaw of the image direction ``angle`` at pixel (u, v) with z-depth ``depth``.

    Unprojects the pixel, then intersects the ray of a second pixel ``step_px`` along ``angle`` with the
    horizontal plane through the first point: the yaw of the horizontal world direction that images along
    ``angle``. Exact for any extrinsics (inverse of :func:`world_yaw_to_image_angle`).
    """
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    u, v, a, z = np.broadcast_arrays(
        np.asarray(u, np.float64), np.asarray(v, np.float64), np.asarray(angle, np.float64), np.asarray(depth)
    )
    p0 = pixel_to_world(u, v, z, K, T)
    ray_cam = np.stack(
        [
            (u + step_px * np.cos(a) - K[0, 2]) / K[0, 0],
            (v + step_px * np.sin(a) - K[1, 2]) / K[1, 1],
            np.ones_like(u),
        ],
        axis=-1,
    )
    ray = ray_cam @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (p0[..., 2] - T[2, 3]) / ray[..., 2]
    d = T[:3, 3] + lam[..., None] * ray - p0
    return np.arctan2(d[..., 1], d[..., 0])


def world_yaw_to_image_angle(
    points: np.ndarray,
    yaw: np.ndarray | float,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    step_m: float = 0.01,
) -> np.ndarray:
    """Image-plane angle of the horizontal world direction ``yaw`` at world ``points [..., 3]``."""
    p0 = np.asarray(points, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    offset = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1) * step_m
    uv0, _ = world_to_pixel(p0, K, T_world_cam)
    uv1, _ = world_to_pixel(p0 + offset, K, T_world_cam)
    d = uv1 - uv0
    return np.arctan2(d[..., 1], d[..., 0])


def table_depth_map(K: np.ndarray, T_world_cam: np.ndarray, table_height: float, shape: tuple[int, int]) -> np.ndarray:
    """Z-depth [H, W] float32 at which each pixel's ray meets the table plane ``world z = table_height``.

    Pixels whose ray never meets the plane in front of the camera get ``nan``.
    """
    H, W = shape
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    u = np.arange(W, dtype=np.float64)
    v = np.arange(H, dtype=np.float64)
    # Ray per unit z-depth in camera frame: ((u-cx)/fx, (v-cy)/fy, 1); its world z-rate is R[2] . ray.
    rate = T[2, 0] * ((u[None, :] - K[0, 2]) / K[0, 0]) + T[2, 1] * ((v[:, None] - K[1, 2]) / K[1, 1]) + T[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (table_height - T[2, 3]) / rate
    z[~(z > 0)] = np.nan
    return z.astype(np.float32)


@dataclass(frozen=True)
class TopDownCamera:
    """A camera looking straight down at the table: ``T_world_cam`` = translation + half turn about x."""

    width: int = 256
    height: int = 256
    fovy_deg: float = 60.0
    cam_x: float = 0.0
    cam_y: float = 0.0
    cam_z: float = 0.9  # world height of the optical centre, metres

    @property
    def K(self) -> np.ndarray:
        """Intrinsics [3, 3] float32 (square pixels, principal point at the image centre)."""
        f = 0.5 * self.height / np.tan(np.deg2rad(self.fovy_deg) / 2)
        return np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1]], dtype=np.float32)

    @property
    def T_world_cam(self) -> np.ndarray:
        """Extrinsics [4, 4] float32: camera x -> world x, camera y -> world -y, optical axis -> world -z."""
        T = np.eye(4, dtype=np.float32)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = (self.cam_x, self.cam_y, self.cam_z)
        return T
