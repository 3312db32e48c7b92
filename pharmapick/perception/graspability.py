"""Whether the cup can take a detected pack's visible face, from perception alone: the face's mask and the depth.

A piece-picker that may pick any of several packs of the same lot picks the one it can grasp best.
:func:`grade_face` says, for one detection, what the cell's own rule (:meth:`Sensing.pickable_slots
<pharmapick.sim.cell.sensing.Sensing.pickable_slots>`) says from the simulator's truth, but from the picture: whether
the cup's outer pads all land somewhere on the visible face (its largest inscribed circle at the face's depth), and
how far the face's plane leans from level (a plane fitted by RANSAC to the face's core, its depth median-filtered:
without the filter the sensor's speckle tilted level faces by 40-55 degrees). :attr:`FaceGrade.order` ranks faces:
one the cup takes first, then nothing lying on it (:func:`~pharmapick.perception.stacking.lying_on`), then level
before leaning. Against the simulator's truth the lean came within a few degrees on the tote's packs (a scratch
check over 120 held-out shifted requests, docs/stock.md section 2).

Why (the same section): a trained policy's attempts succeed on 0.84 of level, free packs, 0.64 of packs leaning
8-15 degrees, 0.27 of those leaning 15-26 degrees and 0.41 of packs with a pack on them, and 34 of 507 attempts on
such packs had a level, free pack of the same lot in view. Choosing that pack instead
(:attr:`CodeIdentifier.graspable_first <pharmapick.perception.codes.CodeIdentifier.graspable_first>`) fulfilled
fewer requests of a work order, so it is off; the grade is here for what should read it next (a perception-only
trigger of the cell's move aside, the policy's view of its target).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.camera import pixel_to_world
from pharmapick.sim.cup import max_lean_deg

__all__ = ["CUP_REACH_M", "LEVEL_DEG", "SEAL_LEAN_DEG", "FaceGrade", "grade_face"]

CUP_REACH_M = 0.007
"""How far the cup's outer pads sit from its axis (m; the gantry's five-pad cup, ``SuctionCup.pad_span``): all
five seal only where the face reaches this far around the grasp point."""
SEAL_LEAN_DEG = max_lean_deg()
"""A face leaning more than this (~25.8 degrees) takes no rigid cup: the cup's own seal rule
(:func:`pharmapick.sim.cup.max_lean_deg` without a bellows), as the cell's :meth:`Sensing.pickable_slots` judges
it."""
LEVEL_DEG = 8.0
"""A face leaning less than this counts as level (the policy's success falls from 0.84 on level, free packs to 0.64
at 8-15 degrees and 0.27 beyond, docs/stock.md section 2)."""
PLANE_INLIER_M = 0.004
"""A face's point lies on a candidate plane within this (m): RANSAC counts them, and the final fit takes only them
(a neighbour's edge bleeding into the mask is not the face)."""
MIN_POINTS = 12
RANSAC_TRIES = 40
CORE_SHARE = 0.4
"""The plane is fitted to the face's core: its pixels at least this share of the largest inscribed radius from the
mask's edge (a detector's mask is coarse at its edges)."""


@dataclass(frozen=True)
class FaceGrade:
    """What the cup can make of one detected pack's visible face."""

    takes_cup: bool
    """The pads all land somewhere on the face, and it leans no more than :data:`SEAL_LEAN_DEG`."""
    lean_deg: float
    """How far the face's fitted plane leans from level (degrees; 0 where too few points to fit)."""
    reach_m: float
    """The largest circle inside the visible face (its radius, m at the face's depth)."""
    covered: bool = False
    """Another detected pack lies on it."""

    @property
    def order(self) -> tuple[bool, bool, bool, float]:
        """Sort key, best first: faces the cup takes, then free ones, then level ones, then the least leaning."""
        return (not self.takes_cup, self.covered, self.lean_deg >= LEVEL_DEG, self.lean_deg)


def _plane_lean(points: np.ndarray, rng: np.random.Generator) -> float:
    """Lean from level (degrees) of the plane most of ``points`` [N, 3] (world, z up) lie on: the best of
    :data:`RANSAC_TRIES` planes through three points (most points within :data:`PLANE_INLIER_M`), refitted to its
    inliers (a mask that bleeds onto a neighbour, or runs over the face's edge, does not tilt it)."""
    n = len(points)
    best, best_count = None, -1
    for _ in range(RANSAC_TRIES):
        a, b, c = points[rng.choice(n, 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(normal))
        if norm < 1e-9:
            continue
        count = int((np.abs((points - a) @ (normal / norm)) < PLANE_INLIER_M).sum())
        if count > best_count:
            best, best_count = (a, normal / norm), count
    if best is not None:
        near = np.abs((points - best[0]) @ best[1]) < PLANE_INLIER_M
        if near.sum() >= MIN_POINTS:
            points = points[near]
    centre = points.mean(0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    return float(np.degrees(np.arccos(min(1.0, abs(float(normal[2]))))))


def grade_face(
    face: np.ndarray | None,
    depth: np.ndarray,
    K: np.ndarray | None,
    T_world_cam: np.ndarray | None,
    covered: bool = False,
    reach_m: float = CUP_REACH_M,
    max_points: int = 600,
) -> FaceGrade:
    """:class:`FaceGrade` of a visible face (``face`` [H, W] bool) in a picture of z-depth ``depth`` (m) from a
    camera ``K``, ``T_world_cam``. Without a face or a camera nothing is known: the face counts as taking the cup,
    level. ``max_points``: the face's points the plane is fitted to (evenly taken)."""
    if face is None or K is None or T_world_cam is None:
        return FaceGrade(True, 0.0, 0.0, covered)
    vs, us = np.nonzero(face & (depth > 0) & np.isfinite(depth))
    if vs.size < MIN_POINTS:
        return FaceGrade(False, 0.0, 0.0, covered)
    z = float(np.median(depth[vs, us]))
    v0, v1, u0, u1 = vs.min(), vs.max() + 1, us.min(), us.max() + 1
    patch = np.pad(face[v0:v1, u0:u1].astype(np.uint8), 1)  # a border: the picture's edge is the face's edge
    inside = cv2.distanceTransform(patch, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    inside_px = float(inside.max())
    reach = inside_px * z / float(K[0, 0])
    core = inside[vs - v0, us - u0] >= CORE_SHARE * inside_px
    cvs, cus = (vs[core], us[core]) if core.sum() >= MIN_POINTS else (vs, us)
    step = max(1, cvs.size // max_points)
    cvs, cus = cvs[::step], cus[::step]
    # the sensor's speckle off: a 5 x 5 median over the face's box (the face's own valid pixels only)
    crop = np.where(face[v0:v1, u0:u1], depth[v0:v1, u0:u1], 0).astype(np.float32)
    smooth = cv2.medianBlur(crop, 5) if min(crop.shape) >= 5 else crop
    z_core = smooth[cvs - v0, cus - u0]
    keep = z_core > 0
    cvs, cus, z_core = cvs[keep], cus[keep], z_core[keep]
    points = pixel_to_world(cus, cvs, z_core, K, T_world_cam)
    rng = np.random.default_rng(len(points))  # the same face, the same fit
    lean = _plane_lean(points, rng) if len(points) >= MIN_POINTS else 0.0
    return FaceGrade(bool(reach >= reach_m and lean <= SEAL_LEAN_DEG), lean, reach, covered)
