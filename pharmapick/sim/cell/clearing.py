"""Moving a pack aside: when every pack of the requested SKU is covered, or leans on a neighbour more steeply than
the cup seals on, the cell first moves one pack that lies on it (or that it leans on) to a free spot of the tote's
floor, and the request's next motion picks the target from the tote that move left (a piece-picker's move).

The choice is a rule, judged as the occlusion verdict is (the simulator's poses and contacts, the clean depth):
among the requested SKU's packs, the one with the fewest packs lying on it; of what lies on it (else of what it
touches, the neighbour it leans on) and what lies on those, the highest pack of another SKU whose own top face
takes the cup and on which nothing but the target lies (a pack the target leans on is pulled from under it); its
grasp point where the cup's pads fit deepest inside that face; the free spot, where that pack lies square to the
tote on its floor, clear of every other pack and wall by :data:`SPOT_GAP_M`, farthest from the target
(:func:`free_spot`: the floor rasterized at :data:`FLOOR_CELL_M`, one erosion per orientation).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.sim.scenes import TOTE_WALL_M, footprints, rects_overlap

FLOOR_CELL_M = 0.005
"""The floor raster's cell (m)."""
SPOT_GAP_M = 0.01
"""A free spot keeps this much floor between the moved pack and every other pack and wall (m)."""
LEAN_MOVE_DEG = 15.0
"""A chosen pack leaning more than this on another is freed first (:func:`burdened`): the scripted grasp on the
pack's visible face lifts 0.81 of tote packs leaning 8-15 degrees but 0.30 of those leaning 15-26 (47 held-out
requests, 2026-12-24; 0.91 lying flat with nothing on them, 0.31 with a pack on them). A bellows cup
(``criteria.bellows_deg``) meets a leaning face, so the limit rises by its tilt: with 25 degrees the same grasp lifts
0.97 of packs leaning 15-26 degrees and 0.74 of those leaning 26-35 (docs/stock.md section 2)."""


@dataclass(frozen=True)
class Clearing:
    """One move aside: the pack ``slot`` lifted at ``grasp`` (x, y, z, yaw) and set down at ``place`` (x, y, yaw),
    freeing the requested SKU's pack ``target``."""

    slot: int
    target: int
    grasp: np.ndarray
    place: np.ndarray


def lying_on(i: int, pos: np.ndarray, polys: np.ndarray, present: np.ndarray) -> list[int]:
    """The present packs whose centre is higher than pack ``i``'s and whose footprint overlaps its (``polys``
    [N, 4, 2]: :func:`~pharmapick.sim.scenes.footprints`)."""
    return [
        int(j)
        for j in np.flatnonzero(present)
        if j != i and pos[j, 2] > pos[i, 2] and rects_overlap(polys[i], polys[j])
    ]


def free_spot(
    size: np.ndarray,
    polys: np.ndarray,
    others: np.ndarray,
    centre: np.ndarray,
    tote_size: tuple[float, float],
    away_from: np.ndarray,
) -> np.ndarray | None:
    """Where a pack of full ``size`` fits on the tote's floor (interior ``tote_size`` minus the walls, centred on
    ``centre``) clear of the footprints ``polys[others]`` by :data:`SPOT_GAP_M`: (x, y, yaw), the spot farthest from
    ``away_from`` (x, y), the pack square to the tote (yaw 0 or 90 degrees); None when none fits."""
    cell = FLOOR_CELL_M
    wall = TOTE_WALL_M[0]
    ix, iy = tote_size[0] / 2 - wall, tote_size[1] / 2 - wall
    nx, ny = int(2 * ix / cell), int(2 * iy / cell)
    occupied = np.zeros((ny, nx), np.uint8)
    for poly in polys[others]:
        px = np.round((poly - centre[:2] + (ix, iy)) / cell * 16).astype(np.int32)
        cv2.fillConvexPoly(occupied, px, 1, cv2.LINE_8, shift=4)
    free = np.pad(1 - occupied, 1)  # the walls: the border is occupied
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = 0
    best, best_d = None, -1.0
    for a, (hx, hy) in ((0.0, size[:2] / 2), (np.pi / 2, size[1::-1] / 2)):
        ex, ey = hx + SPOT_GAP_M, hy + SPOT_GAP_M
        kernel = np.ones((2 * int(np.ceil(ey / cell)) + 1, 2 * int(np.ceil(ex / cell)) + 1), np.uint8)
        fits = cv2.erode(free, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)[1:-1, 1:-1]
        vs, us = np.nonzero(fits)
        if not len(vs):
            continue
        xy = np.stack([(us + 0.5) * cell - ix, (vs + 0.5) * cell - iy], axis=1) + centre[:2]
        dist = np.linalg.norm(xy - np.asarray(away_from)[:2], axis=1)
        k = int(np.argmax(dist))
        if dist[k] > best_d:
            best, best_d = np.array([xy[k, 0], xy[k, 1], a]), float(dist[k])
    return best


def lean_deg(rot: np.ndarray) -> float:
    """How far a box (rotation [3, 3]) leans: the angle (degrees) of its most upward axis from the vertical."""
    return float(np.degrees(np.arccos(np.clip(np.abs(rot[2]).max(), 0.0, 1.0))))


def burdened(task, slot: int) -> bool:
    """Whether the pack in ``slot`` is one a pick would pull from under another or catch leaning: a pack lies on it,
    or it leans more than :data:`LEAN_MOVE_DEG` (plus what the cup's bellows meets) with its weight on another pack."""
    pick, d = task.pick, task.mj_data
    pos = d.xpos[pick.box_body]
    polys = footprints(pos, pick.slot_size, task.cell_model.box_yaws())
    if lying_on(slot, pos, polys, pick.present):
        return True
    rot = d.xmat[pick.box_body[slot]].reshape(3, 3)
    limit = LEAN_MOVE_DEG + pick.criteria.bellows_deg
    return lean_deg(rot) > limit and bool(resting_on(slot, pos, polys, pick.present))


def resting_on(i: int, pos: np.ndarray, polys: np.ndarray, present: np.ndarray) -> list[int]:
    """The present packs pack ``i`` lies on (``i`` is in their :func:`lying_on`)."""
    return [int(k) for k in np.flatnonzero(present) if k != i and i in lying_on(int(k), pos, polys, present)]


def plan_clearing(task, grasp_of, targets: list[int] | None = None) -> Clearing | None:
    """The move aside that frees a pack of the requested SKU (see the module's rule), or None when none can:
    ``task`` the :class:`~pharmapick.sim.task.PharmacyPick` (the picture taken), ``grasp_of(slot)`` the cup's pose
    on a pack's top face, or None where its face does not take the cup
    (:meth:`~pharmapick.sim.cell.sensing.Sensing.grasp_on_face`); ``targets``: free one of these packs (None: any
    of the requested SKU's)."""
    pick, d = task.pick, task.mj_data
    pos = d.xpos[pick.box_body]
    yaws = task.cell_model.box_yaws()
    polys = footprints(pos, pick.slot_size, yaws)
    present = pick.present
    if targets is None:
        targets = [int(i) for i in np.flatnonzero((np.array(pick.slot_drugs) == pick.target_drug) & present)]
    ranked = sorted(targets, key=lambda i: (len(lying_on(i, pos, polys, present)), i))
    tops = task.cell_model.box_tops()
    scene = task.scene
    centre = task.table.offset[:2] + np.array([np.mean(scene.x_range), np.mean(scene.y_range)])
    for target in ranked:
        over = lying_on(target, pos, polys, present)
        near = over or resting_on(target, pos, polys, present)
        near = near or [j for j in task.cell_model.touching(target) if present[j]]
        # What lies on a candidate (but the target, which may lean on it) comes first: the top of the pile moves.
        seen, frontier = set(near), list(near)
        while frontier:
            j = frontier.pop()
            for k in lying_on(j, pos, polys, present):
                if k != target and k not in seen:
                    seen.add(k)
                    frontier.append(k)
        for j in sorted(seen, key=lambda j: -tops[j]):
            if pick.slot_drugs[j] == pick.target_drug or set(lying_on(j, pos, polys, present)) - {target}:
                continue
            grasp = grasp_of(j)
            if grasp is None:
                continue
            others = np.flatnonzero(present & (np.arange(len(present)) != j))
            place = free_spot(pick.slot_size[j], polys, others, centre, scene.tote_size, pos[target])
            if place is not None:
                return Clearing(slot=j, target=target, grasp=grasp, place=place)
    return None
