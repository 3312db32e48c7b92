"""Grasp-detection accuracy against simulator ground truth (the paper's Tables 2-4).

* Cornell rectangle metric: a predicted grasp rectangle is correct when its IoU with the ground-truth suction
  rectangle exceeds 0.25 and their angles differ by less than 30 deg (angles compared modulo pi, since a
  rectangle is symmetric under a half turn). Here the ground-truth suction rectangle is the target's top face.
* Suction-point accuracy: the predicted contact point lies in the ideal adsorption area, the central
  ``inner_fraction`` (default 0.5) of the target's top face in each direction.

Rectangles are (cx, cy, w, h, theta) with ``theta`` the direction of the ``w`` side (radians), in any
consistent planar unit: pixels, or metres in the world's horizontal plane (world rectangles are scaled to
millimetres before ``cv2.rotatedRectangleIntersection``, whose tolerances are tuned for pixel-sized numbers).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "angle_difference",
    "cornell_success",
    "quat_to_yaw",
    "rect_iou",
    "suction_point_success",
    "world_top_face_rect",
]


def angle_difference(a: float | np.ndarray, b: float | np.ndarray, period: float = np.pi) -> np.ndarray:
    """Absolute angle difference modulo ``period`` (pi for rectangles), in ``[0, period/2]``."""
    d = (np.asarray(a, np.float64) - np.asarray(b, np.float64)) % period
    return np.minimum(d, period - d)


def rect_iou(a: np.ndarray, b: np.ndarray, scale: float = 1.0) -> float:
    """IoU of two rotated rectangles (cx, cy, w, h, theta); ``scale`` multiplies lengths first."""
    ra, rb = (
        (
            (float(r[0]) * scale, float(r[1]) * scale),
            (float(r[2]) * scale, float(r[3]) * scale),
            np.rad2deg(r[4]),
        )
        for r in (np.asarray(a, np.float64), np.asarray(b, np.float64))
    )
    area_a, area_b = ra[1][0] * ra[1][1], rb[1][0] * rb[1][1]
    if area_a <= 0 or area_b <= 0:
        return 0.0
    kind, pts = cv2.rotatedRectangleIntersection(ra, rb)
    if kind == cv2.INTERSECT_NONE or pts is None or len(pts) < 3:
        return 0.0
    inter = float(cv2.contourArea(cv2.convexHull(pts)))
    return inter / (area_a + area_b - inter)


def cornell_success(
    pred: np.ndarray,
    truth: np.ndarray,
    *,
    iou_threshold: float = 0.25,
    angle_threshold_deg: float = 30.0,
    scale: float = 1.0,
) -> bool:
    """Cornell rectangle metric: IoU > ``iou_threshold`` and angle difference < ``angle_threshold_deg``."""
    angle_ok = angle_difference(pred[4], truth[4]) < np.deg2rad(angle_threshold_deg)
    return bool(angle_ok and rect_iou(pred, truth, scale) > iou_threshold)


def quat_to_yaw(q: np.ndarray) -> np.ndarray:
    """Yaw about world z of quaternions (qw, qx, qy, qz) ``[..., 4]``."""
    w, x, y, z = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def world_top_face_rect(box_pose: np.ndarray, box_size: np.ndarray) -> np.ndarray:
    """World top-face rectangle (x, y, length, width, yaw) [..., 5] from pose [..., 7] and size [..., 3]."""
    p = np.asarray(box_pose, np.float64)
    s = np.asarray(box_size, np.float64)
    return np.concatenate([p[..., :2], s[..., :2], quat_to_yaw(p[..., 3:7])[..., None]], axis=-1)


def suction_point_success(point_xy: np.ndarray, top_face: np.ndarray, inner_fraction: float = 0.5) -> np.ndarray:
    """Whether points ``[..., 2]`` lie in the central ``inner_fraction`` (per axis) of rects ``[..., 5]``."""
    p = np.asarray(point_xy, np.float64)
    r = np.asarray(top_face, np.float64)
    dx, dy = p[..., 0] - r[..., 0], p[..., 1] - r[..., 1]
    c, s = np.cos(r[..., 4]), np.sin(r[..., 4])
    along, across = c * dx + s * dy, -s * dx + c * dy
    return (np.abs(along) <= inner_fraction * r[..., 2] / 2) & (np.abs(across) <= inner_fraction * r[..., 3] / 2)
