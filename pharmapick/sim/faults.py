"""Faults in the cell: what goes wrong in a real pick cell now and then, drawn per attempt, and what the cell sees.

Each attempt's faults are drawn from its own per-episode stream (``faults``, :data:`~pharmapick.sim.cell.seeds.STREAMS`)
from (seed, episode) alone, so a seeded run is reproducible, and :class:`FaultsConfig` with every rate 0 (``none``)
draws nothing and changes nothing. Five kinds, each with its outcome reason (:data:`FAULT_REASONS`):

- ``vacuum_lost``: the vacuum supply is cut (or the seal tears and the vacuum leaks away over 0.1-0.3 s) during the
  lift or the hold (the transfer); the pack falls back onto what is below it. The cell sees it on its vacuum sensor:
  the line vacuum falls below what even an open cup holds (:data:`VACUUM_FLOOR`) while the valve is open.
- ``frame_dropped`` / ``frame_frozen`` / ``depth_dropout``: the camera hands over no frame, the previous frame
  again (its frame number too), or a frame with a burst of zero depth. The cell checks every frame
  (:func:`frame_problem`) and retakes up to :data:`FRAME_RETAKES` times; a frame still bad ends the attempt with
  the reason, with no motion (no pick on a picture it does not trust).
- ``camera_knocked``: the camera's pose turns by 0.5-2 degrees about a horizontal axis and stays so (for this seed's
  cell). The cell fits the table plane to each picture's depth through the camera it is told (:func:`table_tilt_deg`);
  a plane tilted more than :data:`KNOCK_DETECT_DEG` means the calibration no longer holds: it recalibrates
  (the ChArUco rig, :mod:`pharmapick.sim.calibration`) and goes on with the new calibration.
- ``load_cell_drift``: the wrist load cell's zero drifts by 5-40 g. The cell zeroes (tares) the scale before each
  attempt with nothing on the cup; a zero off by more than :data:`TARE_DEADBAND_G` is taken off every reading.
- ``robot_stopped``: the robot's drives stop mid-motion (a protective stop) and hold where they are. The cell's
  following-error watchdog sees a joint no longer follow its command (:data:`FOLLOWING_ERROR`) while its drive does
  not push (:data:`STOPPED_EFFORT`: a blocked robot pushes) and ends the attempt; the run goes on.

The cell's monitors (the frame, camera, vacuum and drive checks and the tare) run when faults are modelled
(:attr:`FaultsConfig.active`): under ``none`` nothing of this module runs, so that a deliberate miscalibration
(``randomization.calibration_error_deg``) stays what the robustness table measures. Ground truth of what was injected is
kept (:attr:`FaultLog.injected`, for metrics only, as the randomization's draws
are); what the cell noticed (:attr:`FaultLog.detected`) comes from its sensors alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pharmapick.validation import config_from_any, setting

__all__ = [
    "FAULT_REASONS",
    "FRAME_FAULTS",
    "FaultDraw",
    "FaultLog",
    "FaultsConfig",
    "draw_faults",
    "fault_mask",
    "frame_problem",
    "table_tilt_deg",
]

FAULT_REASONS = (
    "vacuum_lost",
    "frame_dropped",
    "frame_frozen",
    "depth_dropout",
    "camera_knocked",
    "load_cell_drift",
    "robot_stopped",
)
"""The faults, each an outcome reason (appended to :data:`~pharmapick.sim.outcomes.REASONS`), in bit order of the
outcome's ``faults`` and ``faults_injected`` masks (:func:`fault_mask`)."""
FRAME_FAULTS = ("frame_dropped", "frame_frozen", "depth_dropout")
PRESETS = ("none", "standard")
"""The options of the ``faults`` config group (``conf/faults/<name>.yaml``)."""
FRAME_RETAKES = 2
"""How many times the cell retakes a picture it rejects before it gives the attempt up (a GigE/USB3 driver's
typical frame-timeout retry)."""
DEPTH_INVALID_MAX = 0.5
"""A frame with more than this share of zero-depth pixels is rejected (``depth_dropout``) whatever its pattern."""
DEPTH_ROW_DEAD = 0.9
"""A row of the depth image with more than this share of zero pixels is dead (a burst drops whole rows)."""
DEPTH_DEAD_ROWS_MAX = 0.05
"""A frame with more than this share of dead rows is rejected (``depth_dropout``). The randomized sensors' edge,
dark-surface and hole dropouts are scattered: they leave no dead row, though they zero 0.02-0.03 of a separated cell's
depth and 0.08 (``standard``) to 0.21 (``shifted``) of a dense tote's (25 pictures each, 2026-12-24); the share of
zero depth over the whole frame (0.15 before) rejected 1343 of 2,000 unfaulted tote pictures."""
REFERENCE_MAX_DEG = 5.0
"""The table plane's fit considers planes within this of level (degrees): a knock turns it by at most ~2."""
REFERENCE_AT_M = 0.01
"""... and passing within this of the table top under the camera (m): a pack's top lies 14 mm or more higher."""
PLANE_INLIER_M = 0.006
"""A point lies on the fitted plane within this (m): wide enough to take in the whole floor through the sensor's
correlated depth error (the ``shifted`` sensor's smooth few-millimetre field), so the fit averages that error over
all of it instead of following one patch of floor between a tote's packs."""
KNOCK_DETECT_DEG = 0.4
"""The table plane fitted through the told camera tilted more than this (degrees) means the camera moved."""
VACUUM_FLOOR = 0.05
"""Line vacuum (fraction of full) below which, with the valve open, the supply or the seal failed: an open cup still
holds the seal model's leak level (0.1)."""
TARE_DEADBAND_G = 2.0
"""The scale is re-zeroed when its empty reading is off by more than this (grams): twice the reading noise
(``criteria.load_cell_noise_g``); a sound load cell reads within 0.01 g (gantry) and 0.7 g (Panda, still swaying)."""
FOLLOWING_ERROR = 0.03
"""A joint this far (m or rad) from its command for :data:`FOLLOWING_CHUNKS` control chunks means the drives
stopped (while they move, the gantry's servos lag their command by at most 0.015 m and the Panda's by 0.024 rad:
measured)."""
FOLLOWING_CHUNKS = 3
STOPPED_EFFORT = 0.25
"""A lagging joint whose drive exerts less than this share of a running servo's effort at that lag has stopped; one
that pushes is blocked (a collision, the cup sealed on a fixed surface), which is the attempt's own failure."""


@dataclass
class FaultsConfig:
    """Per-attempt rates of the cell's faults (group ``faults``: none | standard). Every rate is the probability that
    an attempt meets the fault; all 0 (``none``): the cell of before, bit for bit."""

    name: str = "none"
    vacuum_lost: float = setting(0.0, ge=0, le=1)
    """The vacuum is lost during the lift or the hold (the transfer): the pack falls."""
    vacuum_leak_share: float = setting(0.5, ge=0, le=1)
    """Of the vacuum faults, the share that are a leaking seal (the vacuum decays over 0.1-0.3 s) rather than a cut
    supply (gone at once)."""
    frame_dropped: float = setting(0.0, ge=0, le=1)
    """The camera hands over no frame."""
    frame_frozen: float = setting(0.0, ge=0, le=1)
    """The camera hands over its previous frame again."""
    depth_dropout: float = setting(0.0, ge=0, le=1)
    """A burst of zero depth covers part of the frame."""
    frame_burst: tuple[int, int] = setting((1, 3), length=2, ordered=True, ge=1, le=10)
    """How many consecutive frames a frame fault spoils (uniform, inclusive): more than ``FRAME_RETAKES`` + 1 ends the
    attempt."""
    depth_dropout_share: tuple[float, float] = setting((0.3, 0.7), length=2, ordered=True, gt=0, le=1)
    """The share of the picture's rows a depth burst zeroes (uniform)."""
    camera_knocked: float = setting(0.0, ge=0, le=1)
    """The camera is knocked before this attempt's picture (and stays knocked for the seed's cell)."""
    camera_knock_deg: tuple[float, float] = setting((0.5, 2.0), length=2, ordered=True, ge=0, le=10)
    """How far a knock turns the camera (degrees, uniform), about a horizontal axis drawn uniformly."""
    load_cell_drift: float = setting(0.0, ge=0, le=1)
    """The wrist load cell's zero has drifted during this attempt."""
    load_cell_drift_g: tuple[float, float] = setting((5.0, 40.0), length=2, ordered=True, ge=0, le=1000)
    """How far (grams, uniform, either sign) the zero drifted."""
    robot_stopped: float = setting(0.0, ge=0, le=1)
    """The robot's drives stop during the attempt's descent or lift."""

    @property
    def active(self) -> bool:
        """Whether any fault can happen (False: nothing is drawn)."""
        return any(getattr(self, n) > 0 for n in _RATES)

    @classmethod
    def from_any(cls, value: FaultsConfig | dict | None) -> FaultsConfig:
        """A config from a config, a dict of its fields (unknown keys: a one-line ValueError) or None (none)."""
        return config_from_any(cls, value, "faults")


_RATES = ("vacuum_lost", *FRAME_FAULTS, "camera_knocked", "load_cell_drift", "robot_stopped")


@dataclass
class FaultDraw:
    """One attempt's faults (drawn by :func:`draw_faults`)."""

    vacuum_after_s: float | None = None
    """Seconds after the suction first goes on at which the vacuum fails (None: it does not)."""
    vacuum_decay_s: float = 0.0
    """How long the vacuum takes to go (0: a cut supply; > 0: a leaking seal)."""
    frames: list[str] = field(default_factory=list)
    """The frame fault of each of this attempt's next pictures (one of :data:`FRAME_FAULTS`)."""
    depth_rows: tuple[float, float] = (0.0, 0.0)
    """A depth burst's rows (fractions of the height: start, end)."""
    knock: np.ndarray | None = None
    """The knock's rotation vector in the camera frame (radians; None: no knock)."""
    drift_g: float = 0.0
    """The load cell's zero offset (grams)."""
    stop_after_s: float | None = None
    """Seconds after the attempt starts after which the drives stop, at their next commanded move (None: they do
    not)."""


def draw_faults(cfg: FaultsConfig, rng: np.random.Generator) -> FaultDraw:
    """One attempt's faults from its ``faults`` stream. Every value is drawn whatever the rates, in a fixed order, so
    that one fault's draws never depend on another's rate."""
    u = rng.random(7)
    vac_after, vac_leak, vac_decay = rng.uniform(0.0, 0.4), rng.random(), rng.uniform(0.1, 0.3)
    burst = int(rng.integers(cfg.frame_burst[0], cfg.frame_burst[1] + 1))
    share = rng.uniform(*cfg.depth_dropout_share)
    start = rng.uniform(0.0, 1.0 - share)
    angle = np.deg2rad(rng.uniform(*cfg.camera_knock_deg))
    axis = rng.uniform(0.0, 2 * np.pi)
    drift = rng.uniform(*cfg.load_cell_drift_g) * rng.choice((-1.0, 1.0))
    stop = rng.uniform(0.0, 0.3)
    out = FaultDraw(depth_rows=(start, start + share))
    if u[0] < cfg.vacuum_lost:
        out.vacuum_after_s = vac_after
        out.vacuum_decay_s = vac_decay if vac_leak < cfg.vacuum_leak_share else 0.0
    for k, name in enumerate(FRAME_FAULTS):
        if u[1 + k] < getattr(cfg, name):
            out.frames = [name] * burst
            break
    if u[4] < cfg.camera_knocked:
        out.knock = angle * np.array([np.cos(axis), np.sin(axis), 0.0])  # about a horizontal axis (camera x, y)
    if u[5] < cfg.load_cell_drift:
        out.drift_g = float(drift)
    if u[6] < cfg.robot_stopped:
        out.stop_after_s = stop
    return out


@dataclass
class FaultLog:
    """One attempt's faults: the draw, what bit (``injected``: the simulator's ground truth, for metrics only) and
    what the cell noticed from its own sensors (``detected``)."""

    draw: FaultDraw = field(default_factory=FaultDraw)
    injected: set[str] = field(default_factory=set)
    detected: set[str] = field(default_factory=set)
    failed: str = ""
    """The fault that ended the attempt (its reason), empty when none did."""


def fault_mask(names) -> int:
    """The bit mask of fault names (bit k: :data:`FAULT_REASONS` [k])."""
    return sum(1 << FAULT_REASONS.index(n) for n in set(names))


def frame_problem(frame: dict | None, last_id: int) -> str:
    """What is wrong with a frame the camera handed over, from the frame alone: ``frame_dropped`` (none came),
    ``frame_frozen`` (its frame number is not newer than the last one's), ``depth_dropout`` (more than
    :data:`DEPTH_DEAD_ROWS_MAX` of its rows dead, or :data:`DEPTH_INVALID_MAX` of its depth zero), or empty."""
    if frame is None:
        return "frame_dropped"
    if int(frame["frame_id"]) <= last_id:
        return "frame_frozen"
    invalid = frame["depth"] <= 0
    dead_rows = float(np.mean(invalid.mean(axis=1) > DEPTH_ROW_DEAD))
    if dead_rows > DEPTH_DEAD_ROWS_MAX or invalid.mean() > DEPTH_INVALID_MAX:
        return "depth_dropout"
    return ""


def table_tilt_deg(depth: np.ndarray, K: np.ndarray, T: np.ndarray, table_z: float) -> float:
    """How far (degrees) the largest plane near the table top, fitted to the picture's depth through camera
    (K, T_world_cam), tilts from level: ~0 while the camera is where its calibration says (the table, a tote's floor
    and the packs' tops are all level), the camera's turn when it was knocked. RANSAC (a fixed seed: one answer per
    picture) over the points within 40 mm of the table top, inliers within 2 mm, then least squares on the best
    plane's inliers."""
    H, W = depth.shape
    step = max(1, min(H, W) // 96)  # ~96 x 96 samples are plenty for a plane
    z = depth[::step, ::step].astype(float)
    v, u = np.mgrid[0:H:step, 0:W:step]
    ok = z > 0
    x = (u[ok] - K[0, 2]) / K[0, 0] * z[ok]
    y = (v[ok] - K[1, 2]) / K[1, 1] * z[ok]
    pts = np.stack([x, y, z[ok]], 1) @ T[:3, :3].T + T[:3, 3]
    pts = pts[np.abs(pts[:, 2] - table_z) < 0.04]
    if len(pts) < 50:
        return 0.0  # too little table in view to tell
    rng = np.random.default_rng(0)
    tri = pts[rng.integers(len(pts), size=(200, 3))]  # [200, 3 points, xyz]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normal, axis=1)
    good = norm > 1e-9
    normal, tri = normal[good] / norm[good, None], tri[good]
    # A reference plane is near level and passes near the table top under the camera (a knock turns it by 0.5-2
    # degrees about the camera): a pack's face, lying higher or leaning, is not one.
    normal *= np.sign(normal[:, 2:3] + 1e-12)
    below = T[:2, 3]
    at_centre = tri[:, 0, 2] - (normal[:, :2] * (below - tri[:, 0, :2])).sum(1) / np.maximum(normal[:, 2], 1e-9)
    ref = (normal[:, 2] > np.cos(np.radians(REFERENCE_MAX_DEG))) & (np.abs(at_centre - table_z) < REFERENCE_AT_M)
    if not ref.any():
        return 0.0
    normal, tri = normal[ref], tri[ref]
    dist = np.abs((pts[None] - tri[:, None, 0]) @ normal[..., None])[..., 0]  # [planes, points]
    inliers = dist < PLANE_INLIER_M
    keep = inliers[int(np.argmax(inliers.sum(1)))]
    if keep.sum() < 50:
        return 0.0
    A = np.c_[pts[keep, :2], np.ones(int(keep.sum()))]
    a, b, _ = np.linalg.lstsq(A, pts[keep, 2], rcond=None)[0]
    return float(np.degrees(np.arctan(np.hypot(a, b))))
