"""Scene definitions (which drugs, how many boxes, pose ranges, which one is requested) and box placement.

A scene is composed from small config pieces (Isaac Lab style): the drug subset, the layout and the pose ranges.
Placement is sampled with the task's own seeded ``numpy.random.Generator`` so a seed fixes the scene.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields, replace

import numpy as np

from pharmapick.sim.catalogue import Catalogue
from pharmapick.validation import Violation, first_violation, setting

LAYOUTS = ("scatter", "clutter", "tote")
STACKED_LAYOUTS = ("clutter", "tote")
"""Layouts where packs lie on others: the request goes to an uncovered one and the scene settles longer."""
TOTE_WALL_M = (0.008, 0.10)
"""The tote's wall thickness and height (m)."""
TARGET_MODES = ("random", "first")


@dataclass
class SceneConfig:
    """What is on the pick table and which drug is requested."""

    name: str = "multi_drug"
    n_boxes: int = setting(4, ge=1)
    """Number of medicine boxes on the table."""
    drugs: list[str] | None = None
    """Drug names to draw from (None: the whole catalogue); :meth:`fits` checks them against it."""
    distinct: bool = True
    """Every box a different drug (False allows repeats)."""
    identical: bool = False
    """All boxes the same drug (identical_pair). In every scene any box of the requested drug counts as the requested
    one (:func:`pharmapick.sim.outcomes.judge`)."""
    layout: str = setting("scatter", choices=LAYOUTS)
    """'scatter': separated boxes; 'clutter': packed, touching, some stacked; 'tote': a walled tote (``tote_size``)
    filled at random, packs touching and stacked up to ``max_layers`` deep, several packs of each of a few SKUs."""
    x_range: tuple[float, float] = setting((-0.12, 0.12), length=2, ordered=True)
    """Box centre x range relative to the table centre, metres."""
    y_range: tuple[float, float] = setting((-0.12, 0.12), length=2, ordered=True)
    """Box centre y range relative to the table centre, metres."""
    yaw_range: tuple[float, float] = setting((-np.pi, np.pi), length=2, ordered=True)
    """Box yaw range, radians."""
    min_gap: float = setting(0.01, ge=0)
    """Minimum clearance between boxes in the scatter layout, metres."""
    stack_fraction: float = setting(0.25, ge=0, le=1)
    """Clutter layout: fraction of boxes placed on top of another box."""
    tote_size: tuple[float, float] = setting((0.60, 0.40), length=2)
    """tote: outer length and width (m), centred on the table (an AutoStore-class 600 x 400 mm bin)."""
    max_layers: int = setting(3, ge=1)
    """tote: packs lie up to this many deep."""
    skus_per_tote: int = setting(8, ge=1)
    """tote: the packs are drawn from this many SKUs (several packs of each, from their lots)."""
    target: str = setting("random", choices=TARGET_MODES)
    """Which box is requested: 'random' or 'first' (slot 0)."""
    contact_radius: float = setting(0.0, ge=0)
    """Physics near the cup only: during an attempt, the packs at rest farther than this (m) from the grasp point,
    and not lying on or under one within it, are held still and touch nothing (each costs contacts every step and
    cannot move unless something reaches it); 0: every pack takes part. ``bench physics --contact-radius`` measures
    what it changes."""
    motions_per_request: int = setting(1, ge=1)
    """A request not served by an attempt is tried again on the scene the attempt left, up to this many attempts
    (motions) in all: the same SKU, the same pack while it is there and uncovered. An attempt that dispensed a wrong
    pack, or found nothing to attempt, ends its request (:data:`~pharmapick.sim.outcomes.FINAL_REASONS`). 1: one
    attempt per request."""
    move_aside: bool = False
    """When every pack of the requested drug is covered (or leans past what the cup seals on) and the request has a
    motion left, the cell moves a pack lying on one (or holding it up) to a free spot of the tote first
    (:mod:`~pharmapick.sim.cell.clearing`, outcome ``moved_aside``), and the next motion picks; False: the request
    ends ``target_occluded``."""
    order_size: int = setting(1, ge=1)
    """Requests served from one set-up of the scene (a work order against one tote): the packs persist across this
    many episodes, a dispensed pack leaves, the rest stays where it fell and settles, and the next request goes to
    a pack still there (:meth:`~pharmapick.sim.cell.placement.ScenePlacement.next_request`). The scene is set up
    again when the order ends or no pack is left. 1: a fresh scene every episode."""
    rest_speed: float = setting(0.0005, ge=0)
    """The settle after placing the boxes stops at the first 10-step check at which every box is at rest: moving
    slower than this (m/s), its rim too (angular speed x 5 cm). The settle is at most 10 physics steps in the scatter
    layout and 150 in clutter. 0: always the whole settle (the reference schedule of ``bench physics``)."""

    def fits(self, catalogue: Catalogue) -> Iterator[Violation]:
        """What this scene asks of ``catalogue`` that it lacks: unknown drugs, more distinct drugs than it holds."""
        if self.drugs is not None:
            if not self.drugs:
                yield Violation("drugs", self.drugs, "must name at least one drug (null: the whole catalogue)")
                return
            unknown = [d for d in self.drugs if d not in catalogue.names]
            if unknown:
                valid = ", ".join(catalogue.names)
                yield Violation("drugs", self.drugs, f"unknown drug {unknown[0]!r}; valid drugs: {valid}")
                return
        pool = len(catalogue.indices(self.drugs))
        if self.distinct and not self.identical and self.n_boxes > pool:
            yield Violation(
                "n_boxes", self.n_boxes, f"must be <= {pool}, the distinct drugs available (distinct=false repeats)"
            )

    def validate(self, catalogue: Catalogue) -> None:
        """Raise ValueError for an impossible scene, naming the key, the value and what is allowed."""
        problem = first_violation(self) or next(self.fits(catalogue), None)
        if problem is not None:
            raise ValueError(f"scene {self.name!r}: {problem}")


SCENES: dict[str, SceneConfig] = {
    "single_drug": SceneConfig(name="single_drug", n_boxes=1),
    "multi_drug": SceneConfig(name="multi_drug", n_boxes=4),
    "identical_pair": SceneConfig(name="identical_pair", n_boxes=2, identical=True, distinct=False),
    "clutter": SceneConfig(
        name="clutter",
        n_boxes=9,
        layout="clutter",
        distinct=False,
        x_range=(-0.13, 0.13),
        y_range=(-0.13, 0.13),
    ),
    "tote": SceneConfig(
        name="tote",
        n_boxes=24,
        layout="tote",
        distinct=False,
        x_range=(0.0, 0.0),
        y_range=(0.0, 0.0),
        order_size=12,
        motions_per_request=3,
        move_aside=True,
        contact_radius=0.06,
    ),
}


def make_scene(name_or_cfg: str | SceneConfig | dict, **overrides) -> SceneConfig:
    """A SceneConfig from a preset name, a dict or a SceneConfig, with field overrides."""
    if isinstance(name_or_cfg, SceneConfig):
        cfg = name_or_cfg
    elif isinstance(name_or_cfg, str):
        if name_or_cfg not in SCENES:
            raise ValueError(f"unknown scene {name_or_cfg!r}; valid scenes: {', '.join(SCENES)}")
        cfg = SCENES[name_or_cfg]
    else:
        d = dict(name_or_cfg)
        base = d.pop("preset", None) or d.get("name", "multi_drug")
        cfg = make_scene(base) if base in SCENES else SceneConfig()
        overrides = {**d, **overrides}
    valid = {f.name for f in fields(SceneConfig)}
    bad = sorted(set(overrides) - valid)
    if bad:
        raise ValueError(f"unknown scene option(s) {bad}; valid options: {', '.join(sorted(valid))}")
    for k in ("x_range", "y_range", "yaw_range"):
        if k in overrides and overrides[k] is not None:
            overrides[k] = tuple(float(v) for v in overrides[k])
    if "drugs" in overrides and overrides["drugs"] is not None:
        overrides["drugs"] = [str(d) for d in overrides["drugs"]]
    return replace(cfg, **overrides)


@dataclass
class Placement:
    """Sampled scene: per slot the drug index, the box centre (x, y, z) and the yaw, plus the requested slot."""

    drugs: list[int]
    positions: np.ndarray
    yaws: np.ndarray
    target_slot: int
    stacked: list[bool] = field(default_factory=list)


def _corners(cx: float, cy: float, hx: float, hy: float, yaw: float) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    return [(cx + c * lx - s * ly, cy + s * lx + c * ly) for lx, ly in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]


def rects_overlap(a, b, gap: float = 0.0) -> bool:
    """Separating-axis test for two rectangles given by their 4 corners in order, with a clearance `gap`."""
    a = [(float(x), float(y)) for x, y in a]  # plain floats: much faster than numpy on 4x2 arrays
    b = [(float(x), float(y)) for x, y in b]
    ax, ay = (a[0][0] + a[2][0]) / 2, (a[0][1] + a[2][1]) / 2
    bx, by = (b[0][0] + b[2][0]) / 2, (b[0][1] + b[2][1]) / 2
    ra = 0.5 * math.hypot(a[0][0] - a[2][0], a[0][1] - a[2][1])
    rb = 0.5 * math.hypot(b[0][0] - b[2][0], b[0][1] - b[2][1])
    if (ax - bx) ** 2 + (ay - by) ** 2 > (ra + rb + gap) ** 2:  # bounding circles apart: cheap early exit
        return False
    for poly in (a, b):
        for i in range(4):
            ex, ey = poly[(i + 1) % 4][0] - poly[i][0], poly[(i + 1) % 4][1] - poly[i][1]
            n = math.hypot(ex, ey) + 1e-12
            nx, ny = -ey / n, ex / n
            pa = [x * nx + y * ny for x, y in a]
            pb = [x * nx + y * ny for x, y in b]
            if max(pa) + gap <= min(pb) or max(pb) + gap <= min(pa):
                return False
    return True


def sample_placement(
    cfg: SceneConfig,
    catalogue: Catalogue,
    rng: np.random.Generator,
    table_z: float,
    max_tries: int = 200,
    size_delta: np.ndarray | None = None,
) -> Placement:
    """Sample drugs and box poses for one episode (``size_delta`` [n_boxes, 3] m: each pack's size differs from its
    SKU's by this much, drawn by the caller from its own generator so ``rng``'s draws stay the same)."""
    pool = catalogue.indices(cfg.drugs)
    if cfg.layout == "tote":
        return _tote_placement(cfg, catalogue, pool, rng, table_z, size_delta)
    if cfg.identical:
        drugs = [int(rng.choice(pool))] * cfg.n_boxes
    elif cfg.distinct:
        drugs = [int(d) for d in rng.choice(pool, size=cfg.n_boxes, replace=False)]
    else:
        drugs = [int(d) for d in rng.choice(pool, size=cfg.n_boxes, replace=True)]
    sizes = np.array([catalogue[d].size_m for d in drugs])
    if size_delta is not None:
        sizes = sizes + size_delta
    if cfg.layout == "clutter":
        pos, yaws, stacked = _clutter(cfg, sizes, rng, table_z)
    else:
        pos, yaws = _scatter(cfg, sizes, rng, table_z, max_tries)
        stacked = [False] * cfg.n_boxes
    target = _requested_slot(cfg, pos, sizes, yaws, rng)
    return Placement(drugs=drugs, positions=pos, yaws=yaws, target_slot=target, stacked=stacked)


def _requested_slot(cfg: SceneConfig, pos, sizes, yaws, rng: np.random.Generator) -> int:
    """The requested slot: 0 (``target=first``) or a random one; in the layouts where packs lie on others, a random
    request goes to a pack nothing lies on (a buried one cannot be picked first)."""
    target = 0 if cfg.target == "first" else int(rng.integers(cfg.n_boxes))
    if cfg.layout in STACKED_LAYOUTS and cfg.target == "random":
        free = uncovered_slots(pos, sizes, yaws)
        target = int(rng.choice(free)) if free else target
    return target


def _scatter(cfg, sizes, rng, table_z, max_tries, restarts: int = 50):
    """Place boxes one by one at random, big ones first; when a box finds no free spot in ``max_tries`` draws the
    earlier boxes are in the way, so the whole layout is drawn again (up to ``restarts`` times, same generator:
    a layout that fits first time is exactly what it was without restarts)."""
    n = len(sizes)
    order = np.argsort(-sizes[:, 0] * sizes[:, 1])  # big boxes first: fewer rejections
    for _ in range(restarts):
        pos = np.zeros((n, 3))
        yaws = np.zeros(n)
        placed: list[np.ndarray] = []
        for i in order:
            hx, hy, hz = sizes[i] / 2
            for _ in range(max_tries):
                x, y = rng.uniform(*cfg.x_range), rng.uniform(*cfg.y_range)
                yaw = rng.uniform(*cfg.yaw_range)
                poly = _corners(x, y, hx, hy, yaw)
                if not any(rects_overlap(poly, p, cfg.min_gap) for p in placed):
                    break
            else:
                break  # this box does not fit among the ones placed: draw the layout again
            placed.append(poly)
            pos[i] = (x, y, table_z + hz)
            yaws[i] = yaw
        else:
            return pos, yaws
    raise ValueError(
        f"scene {cfg.name!r}: could not place {n} boxes without overlap in x_range={cfg.x_range}, "
        f"y_range={cfg.y_range} ({restarts} layouts tried); widen the ranges or use fewer boxes"
    )


def _clutter(cfg, sizes, rng, table_z):
    """Pack boxes in touching rows, then put some on top of others (always a smaller one on a bigger one)."""
    n = len(sizes)
    n_stack = int(round(cfg.stack_fraction * n)) if n > 2 else 0
    n_floor = n - n_stack
    pos = np.zeros((n, 3))
    yaws = np.zeros(n)
    base_yaw = rng.uniform(*cfg.yaw_range) if cfg.yaw_range[1] - cfg.yaw_range[0] > 0 else 0.0
    base_yaw = float(np.clip(base_yaw, -0.4, 0.4))
    floor = sorted(range(n), key=lambda i: -sizes[i, 0] * sizes[i, 1])[:n_floor]
    stack = [i for i in range(n) if i not in floor]
    ncols = int(np.ceil(np.sqrt(n_floor)))
    # Lay out rows along y with boxes touching along y (small jitter, no gap).
    row_y = cfg.y_range[0] + 0.02
    col = 0
    row_depth = 0.0
    cursor_x = cfg.x_range[0] + 0.02
    c, s = np.cos(base_yaw), np.sin(base_yaw)
    for i in floor:
        hx, hy, hz = sizes[i] / 2
        if col == ncols:
            col, cursor_x = 0, cfg.x_range[0] + 0.02
            row_y += row_depth
            row_depth = 0.0
        local = np.array([cursor_x + hx, row_y + hy])
        cursor_x += 2 * hx + 0.001
        row_depth = max(row_depth, 2 * hy + 0.001)
        col += 1
        xy = np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
        pos[i] = (xy[0], xy[1], table_z + hz)
        yaws[i] = base_yaw + rng.normal(0, 0.02)
    stacked = [False] * n
    for i in stack:
        hx, hy, hz = sizes[i] / 2
        below = [j for j in floor if sizes[j, 0] >= sizes[i, 0] and sizes[j, 1] >= sizes[i, 1] * 0.8]
        j = int(rng.choice(below)) if below else int(floor[0])
        offset = rng.uniform(-0.3, 0.3, size=2) * sizes[j, :2] / 2
        pos[i] = (pos[j, 0] + offset[0], pos[j, 1] + offset[1], pos[j, 2] + sizes[j, 2] / 2 + hz + 0.0005)
        yaws[i] = yaws[j] + rng.uniform(-0.5, 0.5)
        stacked[i] = True
    # Centre the pack on the requested range.
    centre = np.array([np.mean(cfg.x_range), np.mean(cfg.y_range)])
    shift = centre - pos[floor, :2].mean(axis=0)
    pos[:, :2] += shift
    return pos, yaws, stacked


def _overlapping(a: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Which of the rectangles ``others`` [k, 4, 2] overlap rectangle ``a`` [4, 2] (corners in order): the
    separating-axis test of :func:`rects_overlap` on all of them at once (touching edges do not overlap)."""
    if len(others) == 0:
        return np.zeros(0, bool)

    def normals(r):  # the two edge normals of each rectangle, [..., 2, 2]
        e = np.stack([r[..., 1, :] - r[..., 0, :], r[..., 2, :] - r[..., 1, :]], axis=-2)
        return np.stack([-e[..., 1], e[..., 0]], axis=-1)

    na, nb = normals(a), normals(others)  # [2, 2], [k, 2, 2]
    pa, pb = a @ na.T, others @ na.T  # on a's axes: [4, 2], [k, 4, 2]
    apart = (pa.max(0) <= pb.min(1)) | (pb.max(1) <= pa.min(0))
    qa, qb = np.einsum("pi,kai->kpa", a, nb), np.einsum("kpi,kai->kpa", others, nb)  # on the others' axes
    apart |= (qa.max(1) <= qb.min(1)) | (qb.max(1) <= qa.min(1))
    return ~apart.any(axis=1)


def _tote_placement(cfg, catalogue, pool, rng, table_z, size_delta, draws: int = 10, restarts: int = 8) -> Placement:
    """A tote's SKUs (``skus_per_tote`` of the pool), its packs (each one of them) and their layout
    (:func:`_tote_layout`); the layout is drawn again while a pack finds no place, and after ``restarts`` layouts
    the packs too (a tote of big packs may not hold ``n_boxes`` of them three deep)."""
    for _ in range(draws):
        skus = rng.choice(pool, size=min(cfg.skus_per_tote, len(pool)), replace=False)
        drugs = [int(d) for d in rng.choice(skus, size=cfg.n_boxes, replace=True)]
        sizes = np.array([catalogue[d].size_m for d in drugs])
        if size_delta is not None:
            sizes = sizes + size_delta
        for _ in range(restarts):
            layout = _tote_layout(cfg, sizes, rng, table_z)
            if layout is not None:
                pos, yaws, stacked = layout
                target = _requested_slot(cfg, pos, sizes, yaws, rng)
                return Placement(drugs=drugs, positions=pos, yaws=yaws, target_slot=target, stacked=stacked)
    raise ValueError(
        f"scene {cfg.name!r}: {cfg.n_boxes} packs find no place in the {cfg.tote_size[0]}x{cfg.tote_size[1]} m tote "
        f"at most {cfg.max_layers} deep ({draws} draws of packs, {restarts} layouts each); use fewer packs or a "
        "bigger tote"
    )


def _tote_layout(cfg, sizes, rng, table_z, tries: int = 200):
    """Fill the tote big packs first: each pack at a random pose on the floor where it overlaps none, else (or with
    probability rising with the floor's fill) on top of the packs under a random spot, up to ``max_layers`` deep;
    a pack lies 0.5 mm above the highest top under it, so the settle only closes the gaps."""
    n = len(sizes)
    wall = TOTE_WALL_M[0]
    ix, iy = cfg.tote_size[0] / 2 - wall, cfg.tote_size[1] / 2 - wall
    pos, yaws = np.zeros((n, 3)), np.zeros(n)
    layer = np.zeros(n, dtype=int)
    radius = np.hypot(sizes[:, 0], sizes[:, 1]) / 2  # bounding circles: only packs whose circles meet are tested
    polys = np.zeros((n, 4, 2))
    stacked = [False] * n
    placed: list[int] = []
    for i in np.argsort(-sizes[:, 0] * sizes[:, 1]):
        hx, hy, hz = sizes[i] / 2
        best = None
        for attempt in range(tries):
            yaw = rng.uniform(-np.pi, np.pi)
            ex = abs(np.cos(yaw)) * hx + abs(np.sin(yaw)) * hy  # half extents of the rotated footprint
            ey = abs(np.sin(yaw)) * hx + abs(np.cos(yaw)) * hy
            if ex >= ix or ey >= iy:
                continue
            x, y = rng.uniform(-ix + ex, ix - ex), rng.uniform(-iy + ey, iy - ey)
            poly = np.array(_corners(x, y, hx, hy, yaw))
            idx = np.asarray(placed, dtype=int)
            near = idx[(pos[idx, 0] - x) ** 2 + (pos[idx, 1] - y) ** 2 < (radius[idx] + radius[i]) ** 2]
            under = near[_overlapping(poly, polys[near])].tolist()
            depth = 1 + max((layer[j] for j in under), default=0)
            top = max((pos[j, 2] + sizes[j, 2] / 2 for j in under), default=table_z)
            if best is None or (depth, top) < (best[4], best[5]):
                best = (x, y, yaw, poly, depth, top)  # the shallowest spot drawn so far
            if not under or (depth <= cfg.max_layers and attempt >= 8):
                break  # a free spot on the floor, or after some draws a stack shallow enough
        if best is not None and best[4] > cfg.max_layers:
            best = None
        if best is None:
            return None  # this pack finds no place: the caller draws the layout again
        x, y, yaw, poly, depth, top = best
        pos[i] = (x, y, top + hz + 0.0005)
        yaws[i], polys[i], layer[i] = yaw, poly, depth
        stacked[i] = depth > 1
        placed.append(int(i))
    centre = np.array([np.mean(cfg.x_range), np.mean(cfg.y_range)])
    pos[:, :2] += centre
    return pos, yaws, stacked


def footprints(pos: np.ndarray, sizes: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """Each box's footprint on the table: its 4 corners in order, [N, 4, 2] (m)."""
    return np.array([_corners(p[0], p[1], s[0] / 2, s[1] / 2, y) for p, s, y in zip(pos, sizes, yaws, strict=True)])


def stack_closure(seeds: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """The boxes reached from ``seeds`` [N] bool through overlapping footprints (``polys`` [N, 4, 2]), [N] bool: what
    lies on or under a seed box, what lies on or under those, and so on."""
    reached = np.asarray(seeds, bool).copy()
    frontier = list(np.flatnonzero(reached))
    while frontier:
        i = frontier.pop()
        others = np.flatnonzero(~reached)
        hit = others[_overlapping(polys[i], polys[others])]
        reached[hit] = True
        frontier.extend(hit.tolist())
    return reached


def uncovered_target(target: int, pos: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, rng) -> int:
    """``target``, or, when a box lies over it, a slot no box lies over (drawn with ``rng``; ``target`` if every
    slot is covered). :func:`sample_placement` checks the sampled poses; the task checks again once the boxes have
    settled, because a stacked pack can slide onto its neighbour."""
    if not _covered(target, pos, sizes, yaws):
        return target
    free = uncovered_slots(pos, sizes, yaws)
    return int(rng.choice(free)) if free else target


def uncovered_slots(
    pos: np.ndarray, sizes: np.ndarray, yaws: np.ndarray, present: np.ndarray | None = None
) -> list[int]:
    """The slots no box lies over (no higher box overlaps their footprint); with ``present`` [N] bool, only the
    slots whose pack is still in the scene, and only those lie over others."""
    keep = np.ones(len(pos), bool) if present is None else np.asarray(present, bool)
    idx = np.flatnonzero(keep)
    return [int(idx[k]) for k in range(len(idx)) if not _covered(k, pos[idx], sizes[idx], yaws[idx])]


def retry_slot(cfg: SceneConfig, slot: int, drugs, present: np.ndarray, pos, sizes, yaws) -> int:
    """The pack a request tries again: ``slot`` while it is there and, in the stacked layouts, nothing lies on it,
    else the first present pack of its drug (``drugs`` [N]) nothing lies on, else ``slot``."""
    free = uncovered_slots(pos, sizes, yaws, present) if cfg.layout in STACKED_LAYOUTS else np.flatnonzero(present)
    if slot in free:
        return int(slot)
    same = [int(i) for i in free if drugs[i] == drugs[slot]]
    return same[0] if same else int(slot)


def next_request(
    cfg: SceneConfig,
    present: np.ndarray,
    pos,
    sizes,
    yaws,
    rng: np.random.Generator,
    servable: np.ndarray | None = None,
) -> int:
    """The slot requested next from a scene picked down so far (``present`` [N] bool: the packs still there): the
    first present one (``target=first``) or a random present one, in the stacked layouts one nothing lies on; with
    ``servable`` [N] bool (packs that may be dispensed: not expired), one of those where there is one."""
    left = np.flatnonzero(present)
    if cfg.target == "first":
        return int(left[0])
    if cfg.layout in STACKED_LAYOUTS:
        free = uncovered_slots(pos, sizes, yaws, present)
        left = np.asarray(free) if free else left
    if servable is not None and np.asarray(servable)[left].any():
        left = left[np.asarray(servable)[left]]
    return int(rng.choice(left))


def _covered(i, pos, sizes, yaws) -> bool:
    top_i = pos[i, 2] + sizes[i, 2] / 2
    pi = _corners(pos[i, 0], pos[i, 1], sizes[i, 0] / 2, sizes[i, 1] / 2, yaws[i])
    for j in range(len(pos)):
        if j == i or pos[j, 2] <= top_i:
            continue
        pj = _corners(pos[j, 0], pos[j, 1], sizes[j, 0] / 2, sizes[j, 1] / 2, yaws[j])
        if rects_overlap(pi, pj):
            return True
    return False
