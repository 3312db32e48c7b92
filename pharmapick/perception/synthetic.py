"""Synthetic top-down scenes of drug boxes on a table, in the simulation's observation format (tests, bench).

Only box top faces are drawn (``cv2.fillPoly`` with sub-pixel vertices), which is exact for a top-down camera;
each top face gets its catalogue colour plus a white label stripe over ``label_frac`` of its length.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.camera import TopDownCamera, world_to_pixel
from pharmapick.perception.detectors import DrugDescriptor

__all__ = ["SceneBox", "default_catalogue", "random_scene", "render_scene"]


@dataclass(frozen=True)
class SceneBox:
    """A box lying flat on the table: centre (x, y) in metres, yaw in radians, the drug it holds."""

    x: float
    y: float
    yaw: float
    drug: int
    stacked_on: float = 0.0  # extra height under the box (a stack), metres


def default_catalogue() -> list[DrugDescriptor]:
    """Six distinct drugs with distinct colours and sizes (metres)."""
    return [
        DrugDescriptor((0.85, 0.15, 0.15), (0.10, 0.05, 0.030), "red"),
        DrugDescriptor((0.15, 0.60, 0.20), (0.08, 0.04, 0.025), "green"),
        DrugDescriptor((0.15, 0.25, 0.85), (0.12, 0.06, 0.040), "blue"),
        DrugDescriptor((0.90, 0.80, 0.10), (0.09, 0.03, 0.020), "yellow"),
        DrugDescriptor((0.60, 0.20, 0.70), (0.07, 0.07, 0.035), "purple"),
        DrugDescriptor((0.95, 0.55, 0.10), (0.11, 0.045, 0.030), "orange"),
    ]


def _top_corners(box: SceneBox, size: Sequence[float], z: float) -> np.ndarray:
    """World corners [4, 3] of a box's top face."""
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    hl, hw = size[0] / 2, size[1] / 2
    local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
    xy = local @ np.array([[c, s], [-s, c]]) + (box.x, box.y)
    return np.column_stack([xy, np.full(4, z)])


def render_scene(
    boxes: Sequence[SceneBox],
    catalogue: Sequence[DrugDescriptor],
    camera: TopDownCamera | None = None,
    *,
    table_height: float = 0.0,
    table_rgb: tuple[int, int, int] = (120, 110, 100),
    label_frac: float = 0.2,
    target_slot: int = 0,
) -> dict[str, np.ndarray]:
    """Render rgb/depth/segmentation and the box state under the observation keys of the data contract."""
    camera = camera or TopDownCamera()
    K, T = camera.K, camera.T_world_cam
    H, W = camera.height, camera.width
    rgb = np.empty((H, W, 3), np.uint8)
    rgb[:] = table_rgb
    depth = np.full((H, W), camera.cam_z - table_height, np.float32)
    seg = np.zeros((H, W), np.int32)
    order = sorted(range(len(boxes)), key=lambda i: boxes[i].stacked_on + catalogue[boxes[i].drug].size[2])
    for i in order:
        b = boxes[i]
        size = catalogue[b.drug].size
        z_top = table_height + b.stacked_on + size[2]
        uv, zc = world_to_pixel(_top_corners(b, size, z_top), K, T)
        pts = [np.round(uv * 16).astype(np.int32)]
        cv2.fillPoly(rgb, pts, tuple(int(round(255 * c)) for c in catalogue[b.drug].rgb), cv2.LINE_8, shift=4)
        cv2.fillPoly(depth, pts, float(zc.mean()), cv2.LINE_8, shift=4)
        cv2.fillPoly(seg, pts, i + 1, cv2.LINE_8, shift=4)
        if label_frac > 0:
            stripe = _top_corners(SceneBox(b.x, b.y, b.yaw, b.drug), (size[0] * label_frac, size[1] * 0.8), z_top)
            suv, _ = world_to_pixel(stripe, K, T)
            cv2.fillPoly(rgb, [np.round(suv * 16).astype(np.int32)], (245, 245, 245), cv2.LINE_8, shift=4)
    n = len(boxes)
    pose = np.zeros((n, 7), np.float32)
    size = np.zeros((n, 3), np.float32)
    for i, b in enumerate(boxes):
        s = catalogue[b.drug].size
        pose[i] = (
            b.x,
            b.y,
            table_height + b.stacked_on + s[2] / 2,
            np.cos(b.yaw / 2),
            0,
            0,
            np.sin(b.yaw / 2),
        )
        size[i] = s
    return {
        "rgb": rgb,
        "depth": depth[..., None],
        "segmentation": seg[..., None].astype(np.int64),
        "intrinsics": K,
        "extrinsics": T,
        "table_height": np.array([table_height], np.float32),
        "target_slot": np.array([target_slot], np.int64),
        "target_drug": np.array([boxes[target_slot].drug if n else -1], np.int64),
        "box_drug": np.array([b.drug for b in boxes], np.int64),
        "box_pose": pose,
        "box_size": size,
    }


def random_scene(
    rng: np.random.Generator,
    catalogue: Sequence[DrugDescriptor],
    n_boxes: int = 4,
    *,
    half_extent_m: float = 0.18,
    min_gap_m: float = 0.02,
) -> list[SceneBox]:
    """Non-overlapping boxes with distinct drugs, placed uniformly (rejection sampling, bounding circles)."""
    drugs = rng.choice(len(catalogue), size=n_boxes, replace=n_boxes > len(catalogue))
    placed: list[SceneBox] = []
    for drug in drugs:
        r = 0.5 * float(np.hypot(*catalogue[drug].size[:2]))
        for _ in range(200):
            x, y = rng.uniform(-half_extent_m + r, half_extent_m - r, 2)
            clear = all(
                np.hypot(x - p.x, y - p.y) > r + 0.5 * np.hypot(*catalogue[p.drug].size[:2]) + min_gap_m for p in placed
            )
            if clear:
                placed.append(SceneBox(float(x), float(y), float(rng.uniform(-np.pi, np.pi)), int(drug)))
                break
    return placed
