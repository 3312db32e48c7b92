"""Synthetic test images: rotated rectangles at known pixel poses, cv2.fillPoly on rgb/depth/seg."""

from __future__ import annotations

import cv2
import numpy as np

from pharmapick.perception.camera import TopDownCamera
from pharmapick.perception.regions import Candidates, extract_candidates

TABLE_DEPTH = 0.9
CAMERA = TopDownCamera(width=256, height=256, fovy_deg=60.0, cam_z=TABLE_DEPTH)  # table at world z = 0
COLOURS = [(220, 40, 40), (40, 160, 60), (40, 60, 220), (230, 200, 30)]


def cut(rgb: np.ndarray, depth: np.ndarray, box, **settings) -> Candidates:
    """:func:`extract_candidates` with these tests' settings (a candidate every 10 px, uncut 64-pixel crops, no box
    context) unless ``settings`` change them."""
    return extract_candidates(
        rgb, depth, box, **{"spacing_px": 10, "crop_size": 64, "pool": 1, "box_channels": False, **settings}
    )


def rect_corners(rect: tuple[float, float, float, float, float]) -> np.ndarray:
    """Corners [4, 2] of (cx, cy, w, h, theta) in OpenCV boxPoints convention."""
    cx, cy, w, h, th = rect
    return cv2.boxPoints(((cx, cy), (w, h), np.rad2deg(th))).astype(np.float64)


def draw_rects(
    rects: list[tuple[float, float, float, float, float]],
    heights: list[float] | None = None,
    size: tuple[int, int] = (256, 256),
) -> dict[str, np.ndarray]:
    """rgb uint8 [H,W,3], depth float32 [H,W,1] (table at TABLE_DEPTH), segmentation int64 [H,W,1]."""
    H, W = size
    heights = heights or [0.03] * len(rects)
    rgb = np.full((H, W, 3), (120, 110, 100), np.uint8)
    depth = np.full((H, W), TABLE_DEPTH, np.float32)
    seg = np.zeros((H, W), np.int32)
    for i, (rect, hgt) in enumerate(zip(rects, heights, strict=True)):
        pts = [np.round(rect_corners(rect) * 16).astype(np.int32)]
        cv2.fillPoly(rgb, pts, COLOURS[i % len(COLOURS)], cv2.LINE_8, shift=4)
        cv2.fillPoly(depth, pts, TABLE_DEPTH - hgt, cv2.LINE_8, shift=4)
        cv2.fillPoly(seg, pts, i + 1, cv2.LINE_8, shift=4)
    return {"rgb": rgb, "depth": depth[..., None], "segmentation": seg[..., None].astype(np.int64)}


def distance_to_rect_sides(points: np.ndarray, rect: tuple[float, ...]) -> np.ndarray:
    """Distances [N, 4] from points [N, 2] to the four side segments of a rotated rectangle."""
    c = rect_corners(rect)
    out = np.empty((len(points), 4))
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        t = np.clip(((points - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        out[:, k] = np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1)
    return out
