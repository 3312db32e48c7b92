"""Candidate grasp regions along the detected drug's boundary (paper: "Candidate capture area generation").

Pipeline for one detection box (cx, cy, w, h, theta):

1. Boundary: inside the detection (grown by ``margin_frac`` and 2 px) the target mask is the set of pixels
   higher than ``min_height_m`` above the table; its outer contour (``cv2.findContours``) is the boundary. Given
   the requested pack's visible top face (``face``: its unoccluded pixels, e.g. from the instance segmentation),
   the mask is that face alone, so in clutter the candidates follow the pack's own visible edge rather than the
   outline of the packs touching or lying on it.
   The table depth is ``table_depth`` when given (a scalar or an [H, W] map, e.g. from
   :func:`~pharmapick.perception.camera.table_depth_map`), else the plane fitted by
   :func:`~pharmapick.perception.depth.estimate_table_depth`.
2. Walk: the contour is oriented clockwise on screen (interior on the walker's right) and starts at its
   top-left pixel (smallest ``v``, then smallest ``u``: OpenCV's raster-scan start). It is simplified with
   ``cv2.approxPolyDP`` (0.75 px, which removes the pixel staircase) and resampled every 1 px of arc length.
3. Candidates: one every ``spacing_px`` of arc length. Each candidate's angle is the inward normal of the line
   ``cv2.fitLine`` fits to the ``spacing_px`` boundary samples centred on it.
4. Size (our Eq. 2; the paper's equation is missing from the text): square boxes of side
   ``s = max(size_factor * max(w, h), min_size_px)``. The box's ``w`` axis is the inward normal ``n``; the
   boundary point ``p`` sits ``background_frac * s`` inside the box's outer edge, so the centre is
   ``c = p + n * s * (1/2 - background_frac)``. With the defaults (0.75, 1/8) every candidate reaches
   ``0.66 max(w, h)`` into the drug, past its centre from any side, and keeps a thin background strip so the
   boundary is visible. (The paper anchors the box's top-left corner on the boundary; anchoring the middle of
   the outer edge keeps the box symmetric about the normal, so crops are rotation-equivariant.)
5. Crops: ``cv2.warpAffine`` of the 4-channel image (RGB in [0, 1], height above the table in metres) into
   ``crop_size`` x ``crop_size``; crop ``+x`` is the inward normal, so the boundary is on the crop's left. With
   ``pool = k > 1`` each crop is then max-pooled k x k (the networks' parameter-free input pooling, done once
   here), so the crops are ``crop_size // k`` pixels.
6. Box context (``box_channels=True``): four constant channels tell each crop where it sits on the detected
   box, in the action's own units: ``(dx, dy)``, the detection centre in the candidate's frame divided by the
   candidate's half side (the ``(nx, ny)`` that would put the cup on the detected centre), and ``(ex, ey)``, the
   detection's half extents along the candidate's axes in the same units. A crop of a large pack shows only part
   of it, so without them the networks cannot tell which part (CoordConv-style coordinates, relative to the box).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from pharmapick.perception.depth import as_depth_2d, estimate_table_depth, height_above_table, valid_depth

__all__ = ["Candidates", "extract_candidates", "walk_boundary"]


@dataclass
class Candidates:
    """Candidate regions of one detection; ``reason`` says why there are none (empty when K > 0)."""

    crops: np.ndarray  # float32 [K, C, S, S]: RGB in [0, 1], height above table (m)[, box context (dx, dy, ex, ey)]
    boxes: np.ndarray  # float32 [K, 5]: cx, cy, w, h, theta (pixels, radians)
    points: np.ndarray  # float32 [K, 2]: boundary points (u, v) the candidates come from
    reason: str = ""
    boundary: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))  # dense walk [M, 2]

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    @classmethod
    def empty(cls, crop_size: int, reason: str, channels: int = 4) -> Candidates:
        """Zero candidates with a reason."""
        return cls(
            crops=np.zeros((0, channels, crop_size, crop_size), np.float32),
            boxes=np.zeros((0, 5), np.float32),
            points=np.zeros((0, 2), np.float32),
            reason=reason,
        )


def walk_boundary(mask: np.ndarray) -> np.ndarray | None:
    """Clockwise boundary [M, 2] of a uint8 mask's largest blob from its top-left pixel, 1 px arc steps."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea)
    if len(c) < 4 or cv2.contourArea(c) < 4:
        return None
    c = c[:, 0, :]
    if cv2.contourArea(c, oriented=True) < 0:  # OpenCV outer contours run counter-clockwise on screen
        c = c[::-1]
    start = c[np.lexsort((c[:, 0], c[:, 1]))[0]].astype(np.float64)
    poly = cv2.approxPolyDP(c.reshape(-1, 1, 2), 0.75, True)[:, 0, :].astype(np.float64)
    closed = np.vstack([poly, poly[:1]])
    seg_len = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    perimeter = arc[-1]
    n = max(int(round(perimeter)), 4)
    s = np.arange(n) * (perimeter / n)
    dense = np.stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])], axis=1)
    first = int(np.argmin(np.sum((dense - start) ** 2, axis=1)))
    return np.roll(dense, -first, axis=0)


def _candidate_frames(dense: np.ndarray, spacing: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points [K, 2] every ``spacing`` samples and their inward unit normals [K, 2].

    Each normal is perpendicular to the least-squares line through the ``spacing`` boundary samples around its point
    (the principal axis of their scatter, what ``cv2.fitLine`` with ``DIST_L2`` fits), all windows at once."""
    m = len(dense)
    k = max(int(np.floor((m - spacing / 2) / spacing)) + 1, 1)
    centres = np.arange(k) * spacing
    window = np.arange(spacing) - spacing // 2
    pts = dense[(centres[:, None] + window[None, :]) % m]  # [K, spacing, 2]
    d = pts - pts.mean(axis=1, keepdims=True)
    sxx, syy, sxy = (d[..., 0] ** 2).sum(1), (d[..., 1] ** 2).sum(1), (d[..., 0] * d[..., 1]).sum(1)
    angle = 0.5 * np.arctan2(2 * sxy, sxx - syy)  # the scatter's principal axis
    vx, vy = np.cos(angle), np.sin(angle)
    walk = dense[(centres + 1) % m] - dense[(centres - 1) % m]
    flip = np.where(vx * walk[:, 0] + vy * walk[:, 1] < 0, -1.0, 1.0)  # along the clockwise walk
    # The right-hand side of a clockwise walk in y-down coordinates is the interior.
    normals = np.stack([-vy * flip, vx * flip], axis=1)
    return dense[centres], normals


BOX_CHANNELS = ("box_dx", "box_dy", "box_ex", "box_ey")


def crop_channels(box_channels: bool) -> int:
    """Channels of a candidate crop: RGB + height, plus the four box-context channels if enabled."""
    return 4 + (len(BOX_CHANNELS) if box_channels else 0)


def box_context(detection: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(dx, dy, ex, ey) [K, 4] of ``detection`` (cx, cy, w, h, theta) seen from each candidate box [K, 5]: its
    centre and half extents in the candidate's frame, divided by the candidate's half sides (action units)."""
    cx, cy, w, h, theta = (float(v) for v in detection)
    c, s = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
    du, dv = cx - boxes[:, 0], cy - boxes[:, 1]
    hx, hy = boxes[:, 2] / 2, boxes[:, 3] / 2
    rel = theta - boxes[:, 4]
    ex = (np.abs(np.cos(rel)) * w / 2 + np.abs(np.sin(rel)) * h / 2) / hx
    ey = (np.abs(np.sin(rel)) * w / 2 + np.abs(np.cos(rel)) * h / 2) / hy
    return np.stack([(c * du + s * dv) / hx, (-s * du + c * dv) / hy, ex, ey], axis=1).astype(np.float32)


def _max_pool(crops: np.ndarray, k: int) -> np.ndarray:
    """k x k max pool of [K, S, S, C] crops: elementwise maxima of strided row, then column slices (a multi-axis
    ``ndarray.max`` is ~10x slower on these shapes)."""
    n, size, _, c = crops.shape
    out = size // k
    r = crops.reshape(n, out, k, size * c)
    rows = functools.reduce(np.maximum, (r[:, :, i] for i in range(k)))  # [n, out, S * C]
    q = rows.reshape(n, out, out, k, c)
    return functools.reduce(np.maximum, (q[:, :, :, i] for i in range(k)))


def crop_pool_problem(crop_size: int, pool: int) -> str | None:
    """Why ``pool`` cannot max-pool ``crop_size`` px crops (None: it can): it must divide them."""
    if pool < 1 or crop_size % pool:
        return f"must be a positive divisor of crop_size ({crop_size})"
    return None


def extract_candidates(
    rgb: np.ndarray,
    depth: np.ndarray,
    box: np.ndarray,
    *,
    spacing_px: int,
    crop_size: int,
    pool: int,
    box_channels: bool,
    table_depth: np.ndarray | float | None = None,
    size_factor: float = 0.75,
    min_size_px: float = 16.0,
    background_frac: float = 0.125,
    margin_frac: float = 0.15,
    min_height_m: float = 0.004,
    max_candidates: int | None = None,
    face: np.ndarray | None = None,
) -> Candidates:
    """Candidate regions along the boundary of the drug inside ``box`` = (cx, cy, w, h, theta); ``face`` [H, W]
    (bool), where given, is the drug's visible top face and replaces the height mask. ``spacing_px``,
    ``crop_size``, ``pool`` (``crop_pool``) and ``box_channels`` have their defaults in
    :class:`~pharmapick.perception.config.PerceptionConfig` only; ``max_candidates`` None keeps every one."""
    if crop_pool_problem(crop_size, pool) is not None:
        raise ValueError(f"pool={pool}: {crop_pool_problem(crop_size, pool)}")
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be [H, W, 3] uint8, got shape {rgb.shape}")
    d = as_depth_2d(depth)
    if d.shape != rgb.shape[:2]:
        raise ValueError(f"depth shape {d.shape} does not match rgb {rgb.shape[:2]}")
    H, W = d.shape
    ok = valid_depth(d)
    out_size = crop_size // pool
    channels = crop_channels(box_channels)
    if d.size == 0 or not ok.any():
        return Candidates.empty(out_size, "no valid depth (empty, NaN or zero)", channels)
    cx, cy, bw, bh, theta = (float(x) for x in np.asarray(box, dtype=np.float64).reshape(5))
    if not np.all(np.isfinite([cx, cy, bw, bh, theta])) or min(bw, bh) < 2:
        return Candidates.empty(out_size, "degenerate detection box", channels)
    if table_depth is None:
        table_depth = estimate_table_depth(d)
        if table_depth is None:
            return Candidates.empty(out_size, "table plane could not be estimated", channels)
    table = np.broadcast_to(np.asarray(table_depth, np.float32), d.shape)

    side = max(size_factor * max(bw, bh), min_size_px)
    grow = (1 + margin_frac, 4.0)
    poly = cv2.boxPoints(((cx, cy), (bw * grow[0] + grow[1], bh * grow[0] + grow[1]), np.rad2deg(theta)))
    reach = 1.1 * side + 2
    x0, y0 = (int(max(np.floor(poly[:, i].min() - reach), 0)) for i in (0, 1))
    x1, y1 = int(min(np.ceil(poly[:, 0].max() + reach), W)), int(min(np.ceil(poly[:, 1].max() + reach), H))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return Candidates.empty(out_size, "detection box outside the image", channels)

    height = height_above_table(d[y0:y1, x0:x1], table[y0:y1, x0:x1])
    inside = np.zeros(height.shape, np.uint8)
    cv2.fillPoly(inside, [np.round((poly - (x0, y0)) * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
    target = height > min_height_m if face is None else np.asarray(face, bool)[y0:y1, x0:x1]
    mask = (target & ok[y0:y1, x0:x1] & inside.astype(bool)).astype(np.uint8)
    dense = walk_boundary(mask)
    if dense is None or len(dense) < 2 * spacing_px:
        return Candidates.empty(out_size, "no target boundary inside the detection", channels)

    points, normals = _candidate_frames(dense, spacing_px)
    if max_candidates is not None and len(points) > max_candidates:
        keep = np.round(np.linspace(0, len(points) - 1, max_candidates)).astype(int)  # keep all sides
        points, normals = points[keep], normals[keep]
    centres = points + normals * side * (0.5 - background_frac)
    angles = np.arctan2(normals[:, 1], normals[:, 0])

    image4 = np.empty(height.shape + (4,), np.float32)
    image4[..., :3] = rgb[y0:y1, x0:x1] * np.float32(1 / 255)
    image4[..., 3] = height
    k = len(points)
    crops = np.empty((k, crop_size, crop_size, 4), np.float32)
    sc = side / crop_size
    half = crop_size / 2 - 0.5
    cos, sin = np.cos(angles) * sc, np.sin(angles) * sc
    tx = centres[:, 0] - x0 - (cos - sin) * half
    ty = centres[:, 1] - y0 - (sin + cos) * half
    M = np.stack([np.stack([cos, -sin, tx], 1), np.stack([sin, cos, ty], 1)], 1)  # [K, 2, 3]
    for i in range(k):  # each crop warped straight into its slot
        cv2.warpAffine(
            image4,
            M[i],
            (crop_size, crop_size),
            dst=crops[i],
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderValue=0,
        )
    if pool > 1:
        crops = _max_pool(crops, pool)
    boxes = np.column_stack([centres + (x0, y0), np.full(k, side), np.full(k, side), angles])
    out = np.empty((k, channels, out_size, out_size), np.float32)  # channels first, written once
    out[:, :4] = crops.transpose(0, 3, 1, 2)
    if box_channels:
        out[:, 4:] = box_context(np.array([cx, cy, bw, bh, theta]), boxes)[:, :, None, None]  # [K, 4] broadcast
    dense += (x0, y0)
    return Candidates(
        crops=out,
        boxes=boxes.astype(np.float32),
        points=(points + (x0, y0)).astype(np.float32),
        boundary=dense.astype(np.float32),
    )
