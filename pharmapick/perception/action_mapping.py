"""Policy action (nx, ny, nz, nw, nh, ntheta) in [-1, 1] <-> world grasp pose (x, y, z, yaw) (paper Eq. 3-6).

The action is interpreted inside the chosen candidate box (cx, cy, w, h, theta) in its own centred frame
``ouv`` whose ``u`` axis is the box's ``w`` axis (direction ``theta``):

* Eq. 5-6 (our form of the paper's missing equations, generalising its ``u' = 128 u + 128`` to a rotated box):
  ``du = nx * w / 2``, ``dv = ny * h / 2`` and ``(u, v) = (cx, cy) + R(theta) (du, dv)``, so ``|nx| = 1`` or
  ``|ny| = 1`` lands exactly on the candidate's border and the grasp never leaves the candidate.
* Depth: ``z_cam = d(u, v) + depth_offset_m + nz * depth_range_m`` where ``d`` is the measured z-depth at the
  nearest pixel; a positive ``nz`` pushes the cup further along the optical axis (into the box for a top-down
  camera). ``depth_offset_m = depth_range_m`` makes the range one-sided (never above the measured surface).
* Footprint (the suction rectangle, used by the Cornell metric and to orient the cup):
  ``w_g = footprint_scale * w * (1 + nw * size_range)``, ``h_g`` likewise with ``nh``, and its angle
  ``theta_g = theta + ntheta * angle_range`` (default +-90 deg, so every orientation is reachable; the two
  suction directions are 90 deg apart as in the paper).
* Visible face (``snap_to_face``, off by default): given the requested pack's visible top face (a mask of its
  unoccluded pixels), a grasp pixel off it moves to the nearest face pixel at least ``face_margin_m`` inside the
  face's edge (the most interior face pixel where none is that far in). A pixel on the face stays where the policy
  put it.
* Eq. 3-4: pixel + depth -> camera frame by ``K`` -> world by ``T_world_cam``
  (:func:`~pharmapick.perception.camera.pixel_to_world`). The world ``yaw`` is the orientation of the
  footprint's long axis, wrapped to ``[-pi/2, pi/2)`` (a rectangle is symmetric under a half turn).

All functions take one image (depth [H, W], K, T) and broadcast over leading batch dims of action and box.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.camera import (
    image_angle_to_world_yaw,
    pixel_to_world,
    world_to_pixel,
    world_yaw_to_image_angle,
    wrap_angle,
)
from pharmapick.perception.depth import as_depth_2d
from pharmapick.validation import setting

__all__ = [
    "ActionMappingConfig",
    "GraspPose",
    "action_to_grasp",
    "action_to_pixel",
    "grasp_to_action",
    "pixel_to_action",
    "sample_depth",
    "snap_to_face",
]


@dataclass(kw_only=True)
class ActionMappingConfig:
    """Ranges of the action mapping; see the module docstring for the equations.

    Keyword-only, so a config can extend it with fields of its own (``PerceptionConfig`` in ``envs/stack.py``
    does, keeping the Hydra keys ``perception.depth_range_m`` etc.): these defaults live here only.
    """

    depth_range_m: float = setting(0.01, ge=0)
    """nz maps to a depth offset of +- this around the measured depth (m)."""
    depth_offset_m: float = setting(0.01)
    """Centre of the nz range relative to the measured depth (m, + = deeper). Equal to depth_range_m: a one-sided
    range that never aims above the measured surface (0.0 = the symmetric +-1 cm range, where negative nz
    stops the cup above the pack: the no_contact failures of docs/results.md)."""
    footprint_scale: float = setting(0.5, gt=0, le=1)
    """Nominal suction footprint as a fraction of the candidate's w, h."""
    size_range: float = setting(0.5, ge=0, lt=1)
    """nw, nh = +-1 scale the footprint by (1 +- size_range)."""
    angle_range: float = setting(np.pi / 2, ge=0, le=np.pi)
    """ntheta = +-1 rotates the footprint by +-angle_range (radians) from the box angle."""
    snap_to_face: bool = False
    """Move a grasp pixel that misses the requested pack's visible top face onto it (see face_margin_m). Off by
    default: measured (docs/results.md section 7), the default training with it ended at 0.74 on multi_drug against
    1.00 without (the moved grasps flatten the reward around the face's edge and the actor drifts there), and the
    candidates on the visible face alone already stop the neighbour mis-picks in clutter."""
    face_margin_m: float = setting(0.008, ge=0)
    """How far inside the visible face's edge a moved grasp lands (m): the cup's outer pads sit 7 mm off its axis,
    so at 8 mm all five seal on the face."""


@dataclass
class GraspPose:
    """A mapped grasp: the world pose for the env plus its image-plane rectangle."""

    world: np.ndarray  # [..., 4] x, y, z, yaw (metres, radians)
    rect: np.ndarray  # [..., 5] image grasp rectangle cx, cy, w, h, theta (pixels, radians)
    valid: np.ndarray  # [...] bool: finite depth at the grasp pixel


def action_to_pixel(action: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Eq. 5-6: (nx, ny) of ``action [..., >=2]`` -> pixel (u, v) ``[..., 2]`` inside ``box [..., 5]``."""
    a = np.asarray(action, dtype=np.float64)
    b = np.asarray(box, dtype=np.float64)
    du, dv = a[..., 0] * b[..., 2] / 2, a[..., 1] * b[..., 3] / 2
    c, s = np.cos(b[..., 4]), np.sin(b[..., 4])
    return np.stack([b[..., 0] + c * du - s * dv, b[..., 1] + s * du + c * dv], axis=-1)


def pixel_to_action(uv: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Inverse of :func:`action_to_pixel`: pixel ``[..., 2]`` -> (nx, ny) ``[..., 2]`` (not clipped)."""
    p = np.asarray(uv, dtype=np.float64)
    b = np.asarray(box, dtype=np.float64)
    du, dv = p[..., 0] - b[..., 0], p[..., 1] - b[..., 1]
    c, s = np.cos(b[..., 4]), np.sin(b[..., 4])
    return np.stack([(c * du + s * dv) / (b[..., 2] / 2), (-s * du + c * dv) / (b[..., 3] / 2)], axis=-1)


HOLE_FILL_RADII_PX = (2, 4)
"""Where the nearest pixel's depth is invalid (a depth camera's dropout: 0 or non-finite), :func:`sample_depth` takes
the median of the valid depths within this many pixels (the smaller window first), as a real pipeline fills holes."""


def sample_depth(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Z-depth at the nearest pixel (clamped to the image) of ``uv [..., 2]``; where that pixel is invalid, the median
    of the valid ones around it (:data:`HOLE_FILL_RADII_PX`); none valid there, or ``uv`` not finite -> nan."""
    d = as_depth_2d(depth)
    p = np.asarray(uv, dtype=np.float64)
    finite = np.isfinite(p).all(axis=-1)
    p = np.where(finite[..., None], p, 0.0)
    u = np.clip(np.rint(p[..., 0]), 0, d.shape[1] - 1).astype(np.intp)
    v = np.clip(np.rint(p[..., 1]), 0, d.shape[0] - 1).astype(np.intp)
    z = d[v, u].astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    holes = np.flatnonzero(finite & ~ok)  # rare: only a dropout under the pixel takes this path
    if holes.size:
        zf, okf, uf, vf = z.reshape(-1), ok.reshape(-1), u.reshape(-1), v.reshape(-1)
        for i in holes:
            for r in HOLE_FILL_RADII_PX:
                win = d[max(vf[i] - r, 0) : vf[i] + r + 1, max(uf[i] - r, 0) : uf[i] + r + 1]
                good = win[np.isfinite(win) & (win > 0)]
                if good.size:
                    zf[i], okf[i] = float(np.median(good)), True
                    break
        z, ok = zf.reshape(z.shape), okf.reshape(ok.shape)
    return np.where(finite & ok, z, np.nan)


def snap_to_face(uv: np.ndarray, face: np.ndarray, margin_px: float) -> np.ndarray:
    """Grasp pixels ``uv [..., 2]`` off the visible face mask ``face [H, W]`` moved to the nearest face pixel at least
    ``margin_px`` inside its edge (the most interior one where none is); pixels on the face are returned as they are.
    An empty mask leaves every pixel unchanged."""
    p = np.array(uv, dtype=np.float64)
    flat = p.reshape(-1, 2)
    H, W = face.shape
    u = np.clip(np.rint(np.nan_to_num(flat[:, 0])), 0, W - 1).astype(np.intp)
    v = np.clip(np.rint(np.nan_to_num(flat[:, 1])), 0, H - 1).astype(np.intp)
    off = ~face[v, u] & np.isfinite(flat).all(axis=1)
    if not off.any() or not face.any():
        return p
    vs, us = np.nonzero(face)
    v0, u0 = vs.min(), us.min()
    patch = np.pad(face[v0 : vs.max() + 1, u0 : us.max() + 1].astype(np.uint8), 1)  # the image edge is an edge
    inside = cv2.distanceTransform(patch, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    deep = inside >= min(margin_px, float(inside.max()))
    dv, du = np.nonzero(deep)
    targets = np.stack([du + u0, dv + v0], axis=1).astype(np.float64)
    for i in np.flatnonzero(off):
        flat[i] = targets[np.argmin(np.sum((targets - flat[i]) ** 2, axis=1))]
    return p


def _footprint(a: np.ndarray, b: np.ndarray, cfg: ActionMappingConfig) -> tuple[np.ndarray, ...]:
    w = cfg.footprint_scale * b[..., 2] * (1 + a[..., 3] * cfg.size_range)
    h = cfg.footprint_scale * b[..., 3] * (1 + a[..., 4] * cfg.size_range)
    theta = b[..., 4] + a[..., 5] * cfg.angle_range
    return w, h, theta


def action_to_grasp(
    action: np.ndarray,
    box: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    cfg: ActionMappingConfig | None = None,
    face: np.ndarray | None = None,
) -> GraspPose:
    """Map actions ``[..., 6]`` in their candidate boxes ``[..., 5]`` to world grasp poses (x, y, z, yaw); with the
    requested pack's visible top face ``face [H, W]`` (bool) a grasp pixel off it moves onto it (``snap_to_face``)."""
    cfg = ActionMappingConfig() if cfg is None else cfg
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    b = np.asarray(box, dtype=np.float64)
    uv = action_to_pixel(a, b)
    if face is not None and cfg.snap_to_face and face.any():
        d = as_depth_2d(depth)
        seen = d[face & np.isfinite(d) & (d > 0)]  # a depth camera's dropouts read 0
        if seen.size:
            uv = snap_to_face(uv, face, cfg.face_margin_m * float(K[0, 0]) / float(np.median(seen)))
    z = sample_depth(depth, uv) + cfg.depth_offset_m + a[..., 2] * cfg.depth_range_m
    xyz = pixel_to_world(uv[..., 0], uv[..., 1], z, K, T_world_cam)
    w, h, theta = _footprint(a, b, cfg)
    long_axis = np.where(w >= h, theta, theta + np.pi / 2)
    yaw = wrap_angle(image_angle_to_world_yaw(uv[..., 0], uv[..., 1], long_axis, z, K, T_world_cam), np.pi)
    rect = np.stack([uv[..., 0], uv[..., 1], w, h, theta], axis=-1)
    world = np.concatenate([xyz, yaw[..., None]], axis=-1)
    return GraspPose(world=world, rect=rect, valid=np.isfinite(world).all(axis=-1))


def grasp_to_action(
    pose: np.ndarray,
    box: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    cfg: ActionMappingConfig | None = None,
    footprint: tuple[float, float] | None = None,
) -> np.ndarray:
    """Inverse mapping: world poses ``[..., 4]`` -> actions ``[..., 6]`` (unclipped; |n| > 1 is outside).

    ``footprint`` = (w_g, h_g) in pixels picks nw, nh; by default the nominal footprint (nw = nh = 0).
    """
    cfg = ActionMappingConfig() if cfg is None else cfg
    p = np.asarray(pose, dtype=np.float64)
    b = np.asarray(box, dtype=np.float64)
    uv, z_cam = world_to_pixel(p[..., :3], K, T_world_cam)
    nxy = pixel_to_action(uv, b)
    nz = (z_cam - sample_depth(depth, uv) - cfg.depth_offset_m) / cfg.depth_range_m
    if footprint is None:
        nw = nh = np.zeros_like(nz)
    else:
        nominal_w, nominal_h = cfg.footprint_scale * b[..., 2], cfg.footprint_scale * b[..., 3]
        nw = (footprint[0] / nominal_w - 1) / cfg.size_range
        nh = (footprint[1] / nominal_h - 1) / cfg.size_range
    w_g = cfg.footprint_scale * b[..., 2] * (1 + nw * cfg.size_range)
    h_g = cfg.footprint_scale * b[..., 3] * (1 + nh * cfg.size_range)
    long_img = world_yaw_to_image_angle(p[..., :3], p[..., 3], K, T_world_cam)
    theta_g = np.where(w_g >= h_g, long_img, long_img - np.pi / 2)
    ntheta = wrap_angle(theta_g - b[..., 4], np.pi) / cfg.angle_range
    return np.concatenate([nxy, np.stack([nz, nw, nh, ntheta], axis=-1)], axis=-1)
