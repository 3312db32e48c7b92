"""Domain randomization of the simulated cell: lights, materials, label art, camera, RGB-D sensor and packs.

A real pick cell differs from the spotless simulated one in two ways, and so do the draws here:

- **per cell** (fixed for an installation: drawn once from the env seed, :meth:`Randomizer.draw_cell`): the camera's
  mounting error (position, rotation) and field of view, the room's light fixtures (direction of the main light,
  extra lamps), the table's colour;
- **per pick** (drawn from (env seed, episode), :meth:`Randomizer.draw_pick`): light intensity, colour temperature
  and ambient level (daylight, flicker), camera vibration around its mount, exposure and white balance, sensor
  noise, and the packs themselves (size +-1 mm and mass within an SKU, friction, label art variant, the cup's seal).

Every draw comes from its own generator seeded by (seed, episode), never from the scene's: the same seed gives the
same scenes (drugs, poses, request) under ``none``, ``standard`` and ``shifted``, so the three are compared on the
same scenes, and an exact resume stays exact. :class:`RandomizationConfig` with all ranges at their neutral values
(``name: none``) changes nothing at all (the task does not even build a :class:`Randomizer`).

The model is edited in place (``mjModel`` fields written between episodes, relative to the values it was compiled
with), not through robosuite's ``DomainRandomizationWrapper``: its colour modder asserts mujoco 3.1.1 (this stack
runs 3.3.7), it perturbs every geom of the model, and it draws from a global generator.

Sources of the ranges (each config in ``conf/randomization/`` names them): robosuite's DomainRandomizationWrapper
defaults (camera +-1 cm, +-0.087 rad, fovy +-5 deg; light direction 0.35 rad, colours +-0.1; mass +-2%, friction
+-10%), Intel RealSense D415 depth RMS error (~0.1-0.2% of range at 0.5-1 m, depth unit 1 mm), Dex-Net 2.0's depth
noise (multiplicative Gamma with shape 1000, correlated Gaussian-process noise), and the issue's pack tolerances.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field, fields

import cv2
import mujoco
import numpy as np

from pharmapick.validation import Violation, config_from_any, setting

__all__ = [
    "DRAW_FIELDS",
    "CALIBRATION_MODES",
    "PRESETS",
    "CellDraw",
    "LabelArt",
    "PickDraw",
    "RandomizationConfig",
    "Randomizer",
    "kelvin_rgb",
    "label_art",
]

PRESETS: tuple[str, ...] = ("none", "standard", "shifted")
"""The options of the ``randomization`` config group (``conf/randomization/<name>.yaml``)."""
CALIBRATION_MODES = ("truth", "estimate")
WINDOW_NOISE_VALUES = 1 << 23
"""Values in the RGB noise bank that windows of the full sensor (printed codes' reads) share: twice the largest
window's (1024 x 1024 x 3)."""
"""What perception is told the camera pose is: ``truth`` (the simulator's, the paper's reproduction) or ``estimate``
(a ChArUco calibration of the cell, :mod:`pharmapick.sim.calibration`); any other value is a calibration JSON path."""


@dataclass
class RandomizationConfig:
    """Ranges of the cell's variation (group ``randomization``). A range (lo, hi) is drawn uniformly; a +-x value
    uniformly in [-x, x]. All at their neutral values: the clean cell of ``none``."""

    name: str = "none"
    calibration: str = "truth"
    """truth | estimate | PATH of a calibration JSON (``python -m pharmapick.calibrate``)."""
    calibration_fixture_mm: float = setting(0.0, ge=0, le=10)
    """estimate: how far (+-, mm, per axis) the calibration board really lies from where its fixture says."""
    calibration_error_mm: float = setting(0.0, ge=0, le=100)
    """A miscalibration: the camera position perception is told is this far (mm) from the calibration's, in a
    direction drawn per cell (an evaluation knob for the robustness table; 0 in every preset)."""
    calibration_error_deg: float = setting(0.0, ge=0, le=10)
    """A miscalibration: the told camera rotation is off by this angle (degrees) about an axis drawn per cell."""
    # ---- per cell
    camera_mount_mm: float = setting(0.0, ge=0, le=50)
    """Camera mounting error per axis, +- mm (fixed per cell)."""
    camera_mount_deg: float = setting(0.0, ge=0, le=10)
    """Camera mounting rotation error about each axis, +- degrees (fixed per cell)."""
    camera_fovy_deg: float = setting(0.0, ge=0, le=10)
    """Vertical field of view error, +- degrees (fixed per cell; nominal 35)."""
    light_dir_rad: float = setting(0.0, ge=0, le=1.5)
    """Direction of the main (directional) light, +- rad about x and y (fixed per cell)."""
    extra_lights: tuple[int, int] = setting((0, 0), length=2, ordered=True, ge=0, le=4)
    """Extra lamps above the table, a count in [lo, hi] (fixed per cell)."""
    table_shade: tuple[float, float] = setting((0.0, 0.0), length=2, ordered=True, ge=-0.3, le=0.6)
    """Added to the table's grey level (0.30-0.35 nominal), fixed per cell."""
    table_tint: float = setting(0.0, ge=0, le=0.3)
    """Per-channel table colour change, +- (fixed per cell)."""
    # ---- per pick: lights
    light_scale: tuple[float, float] = setting((1.0, 1.0), length=2, ordered=True, gt=0, le=3)
    """Intensity of every light (diffuse), a factor."""
    ambient_scale: tuple[float, float] = setting((1.0, 1.0), length=2, ordered=True, ge=0, le=3)
    """Ambient (the head light's ambient and diffuse), a factor."""
    color_temp_k: tuple[float, float] = setting((6500.0, 6500.0), length=2, ordered=True, ge=2000, le=12000)
    """Colour temperature of the lights, kelvin (6500: white)."""
    # ---- per pick: camera
    camera_vibration_mm: float = setting(0.0, ge=0, le=10)
    """Camera position around its mount per pick, +- mm per axis (no calibration knows it)."""
    camera_vibration_deg: float = setting(0.0, ge=0, le=2)
    """Camera rotation around its mount per pick, +- degrees per axis."""
    # ---- per pick: RGB sensor
    exposure: tuple[float, float] = setting((1.0, 1.0), length=2, ordered=True, gt=0, le=3)
    """Image brightness factor (auto-exposure error)."""
    white_balance: float = setting(0.0, ge=0, le=0.5)
    """Red and blue channel gains, +- (white-balance error)."""
    rgb_noise: float = setting(0.0, ge=0, le=50)
    """Per-pixel Gaussian noise, standard deviation in 8-bit levels."""
    # ---- per pick: depth sensor
    depth_noise: float = setting(0.0, ge=0, le=0.1)
    """Axial noise: standard deviation = this x z^2 (m^-1; 0.002 gives 1.0 mm at 0.7 m, a RealSense D415)."""
    depth_correlated_m: float = setting(0.0, ge=0, le=0.02)
    """Spatially correlated depth error (an 8x8 grid of Gaussians, bilinearly upsampled), standard deviation (m)."""
    depth_scale_std: float = setting(0.0, ge=0, le=0.1)
    """Whole-image depth scale error (Dex-Net's multiplicative Gamma, shape 1/std^2), standard deviation."""
    depth_quantum_m: float = setting(0.0, ge=0, le=0.01)
    """Depth quantisation step (m; a z16 stream at 1 mm units: 0.001). 0: none."""
    depth_edge_dropout: float = setting(0.0, ge=0, le=1)
    """Probability that a pixel at a depth edge (a pack's rim) reads invalid (0)."""
    depth_dark_dropout: float = setting(0.0, ge=0, le=1)
    """Probability that a dark pixel (luminance < 40 of 255) reads invalid (0)."""
    depth_holes: tuple[int, int] = setting((0, 0), length=2, ordered=True, ge=0, le=20)
    """Invalid blobs (radius 2-6 px) per image, a count in [lo, hi]."""
    # ---- per pick: packs
    pack_size_mm: float = setting(0.0, ge=0, le=3)
    """Each pack's size per axis within its SKU, +- mm."""
    pack_mass: float = setting(0.0, ge=0, le=0.2)
    """Each pack's mass within its SKU, +- fraction (the interlock's tolerance widens by as much)."""
    pack_friction: float = setting(0.0, ge=0, le=0.5)
    """Each pack's friction, +- fraction."""
    label_variants: tuple[int, int] = setting((0, 0), length=2, ordered=True, ge=0, le=10_000)
    """Label art variant of each pack, an index in [lo, hi] (0: the catalogue's own art; see :func:`label_art`)."""
    seal: tuple[float, float] = setting((1.0, 1.0), length=2, ordered=True, gt=0, le=1.5)
    """Suction seal quality: a factor on the cup's holding force per pick."""

    @property
    def active(self) -> bool:
        """Whether anything varies (False: the task is exactly the clean cell)."""
        neutral = RandomizationConfig()

        def value(cfg, name):
            v = getattr(cfg, name)
            return tuple(v) if isinstance(v, list | tuple) else v

        return any(
            value(self, f.name) != value(neutral, f.name)
            for f in fields(self)
            if f.name not in ("name", "calibration", "calibration_fixture_mm")
        )

    def constraints(self) -> Iterator[Violation]:
        """A calibration is truth, estimate or a .json path."""
        c = self.calibration
        if c not in CALIBRATION_MODES and not str(c).endswith(".json"):
            yield Violation("calibration", c, f"must be one of {', '.join(CALIBRATION_MODES)} or a .json path")

    @classmethod
    def from_any(cls, value: RandomizationConfig | dict | None) -> RandomizationConfig:
        """A config from a config, a dict of its fields (unknown keys: a one-line ValueError) or None (none)."""
        return config_from_any(cls, value, "randomization")


DRAW_FIELDS: tuple[str, ...] = (
    "light_scale",
    "ambient_scale",
    "color_temp_k",
    "light_dir_deg",
    "extra_lights",
    "table_shade",
    "camera_mount_mm",
    "camera_mount_deg",
    "camera_offset_mm",
    "camera_tilt_deg",
    "fovy_deg",
    "exposure",
    "white_balance_red",
    "white_balance_blue",
    "rgb_noise",
    "depth_sigma_mm",
    "depth_scale",
    "depth_invalid",
    "seal",
    "target_label_variant",
    "told_error_mm",
    "told_error_deg",
)
"""The per-episode summary of the draws, in this order: the ``randomization`` observation vector, the MCAP topic
``/sim/randomization`` and ``replay --where`` (e.g. ``light_scale<0.7``). camera_offset_mm / camera_tilt_deg: the
camera's distance and angle from where it was designed to sit (mount + vibration); depth_sigma_mm: the axial noise at
0.7 m; depth_invalid: the share of invalid depth pixels; told_error_mm / told_error_deg: how far the camera pose
perception was told is from the true one this pick (calibration error, miscalibration and vibration together)."""


_NOMINAL_LIGHT_DEG = float(np.degrees(np.arccos(0.96225045)))
"""The clean cell's main light, degrees from straight down (robosuite's arena light)."""


def neutral_summary() -> dict[str, float]:
    """The summary of the clean cell (what ``none`` logs)."""
    return {
        **dict.fromkeys(DRAW_FIELDS, 0.0),
        "light_scale": 1.0,
        "ambient_scale": 1.0,
        "color_temp_k": 6500.0,
        "fovy_deg": 35.0,
        "light_dir_deg": _NOMINAL_LIGHT_DEG,
        "exposure": 1.0,
        "white_balance_red": 1.0,
        "white_balance_blue": 1.0,
        "depth_scale": 1.0,
        "seal": 1.0,
    }


def kelvin_rgb(kelvin: float) -> np.ndarray:
    """RGB factors of a black body at ``kelvin`` (Tanner Helland's fit), 1 at 6500 K."""

    def raw(k: float) -> np.ndarray:
        t = k / 100.0
        r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
        g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
        b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
        return np.clip(np.array([r, g, b]), 1.0, 255.0)

    return raw(kelvin) / raw(6500.0)


@dataclass(frozen=True)
class LabelArt:
    """Where a pack's printed label panel and stripe sit on its top face and their colours (fractions of the half
    sizes; variant 0 is the catalogue's own art)."""

    label_frac: tuple[float, float] = (0.80, 0.70)
    label_offset: tuple[float, float] = (0.0, 0.0)
    stripe_frac: tuple[float, float] = (0.85, 0.07)
    stripe_y: float = 0.84
    box_rgb: tuple[float, float, float] | None = None
    label_rgb: tuple[float, float, float] | None = None
    stripe_rgb: tuple[float, float, float] | None = None


@functools.lru_cache(maxsize=4096)
def label_art(drug_name: str, color, label_color, stripe_color, variant: int) -> LabelArt:
    """Label art variant ``variant`` of a drug: procedural and fixed by (drug name, variant), so variants 0-7 seen in
    training and 8-15 held out for ``shifted`` are the same art in every run. The drug's colours stay recognisable
    (small shade changes); layout, sizes and the stripe's side change."""
    if variant == 0:
        return LabelArt()
    rng = np.random.default_rng([zlib.crc32(drug_name.encode()), int(variant)])
    fx, fy = rng.uniform(0.55, 0.90), rng.uniform(0.45, 0.75)
    ox, oy = rng.uniform(-1, 1, size=2) * (1 - np.array([fx, fy])) * 0.8
    side = 1.0 if rng.random() < 0.5 else -1.0
    stripe_w = rng.uniform(0.04, 0.12)

    def shade(rgb, s):
        return tuple(float(v) for v in np.clip(np.asarray(rgb) + rng.normal(0, s, 3), 0.0, 1.0))

    return LabelArt(
        label_frac=(float(fx), float(fy)),
        label_offset=(float(ox), float(oy)),
        stripe_frac=(float(rng.uniform(0.6, 0.9)), float(stripe_w)),
        stripe_y=float(side * (1.0 - stripe_w - rng.uniform(0.02, 0.08))),
        box_rgb=shade(color, 0.03),
        label_rgb=shade(label_color, 0.05),
        stripe_rgb=shade(stripe_color, 0.08),
    )


@dataclass
class CellDraw:
    """What is fixed for one cell (one env seed)."""

    camera_pos: np.ndarray  # offset of the camera from its design position (m, world)
    camera_rot: np.ndarray  # rotation vector of the mounting error (rad, camera body frame)
    fovy_delta: float
    light_dir: np.ndarray  # unit direction of the main light
    extra_lights: list[tuple[np.ndarray, float]]  # (position, intensity) of each extra lamp
    table_rgb: np.ndarray
    fixture: np.ndarray  # the calibration board's true offset from its fixture (m)
    told_offset: np.ndarray  # the miscalibration's position error (m, world)
    told_rotation: np.ndarray  # the miscalibration's rotation vector (rad, camera frame)


@dataclass
class PickDraw:
    """What changes per pick."""

    light_scale: float
    ambient_scale: float
    color_temp_k: float
    camera_pos: np.ndarray
    camera_rot: np.ndarray
    exposure: float
    white_balance: np.ndarray  # RGB gains
    size_delta: np.ndarray  # [N, 3] m
    mass_scale: np.ndarray  # [N]
    friction_scale: np.ndarray  # [N]
    label_variant: np.ndarray  # [N] int
    seal: float
    sensor_seed: int
    summary: dict[str, float] = field(default_factory=dict)


def _uniform(rng: np.random.Generator, lo_hi) -> float:
    lo, hi = lo_hi
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def rotvec_quat(rotvec: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation vector (rad)."""
    angle = float(np.linalg.norm(rotvec))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    if angle > 0:
        mujoco.mju_axisAngle2Quat(q, rotvec / angle, angle)
    return q


class Randomizer:
    """Draws a cell and its picks from a :class:`RandomizationConfig` and writes them into a compiled model.

    ``remember(model, ...)`` stores the model's compiled values once; every later ``apply_*`` writes the baseline
    plus the draw, so draws never accumulate.
    """

    def __init__(self, cfg: RandomizationConfig):
        self.cfg = cfg
        self._base: dict[str, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------------ draws
    def draw_cell(self, rng: np.random.Generator, table_top_z: float = 0.8) -> CellDraw:
        """The cell's fixed draws (extra lamps 0.6-1.2 m above the table top at ``table_top_z``)."""
        c = self.cfg
        cam_pos = rng.uniform(-1, 1, 3) * c.camera_mount_mm / 1000.0
        cam_rot = np.deg2rad(rng.uniform(-1, 1, 3) * c.camera_mount_deg)
        fovy = float(rng.uniform(-1, 1) * c.camera_fovy_deg)
        tilt = rng.uniform(-1, 1, 2) * c.light_dir_rad
        d = np.array([-0.19245009 + math.sin(tilt[0]), -0.19245009 + math.sin(tilt[1]), -0.96225045])
        n_extra = int(rng.integers(c.extra_lights[0], c.extra_lights[1] + 1))
        extra = [
            (
                np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), table_top_z + rng.uniform(0.6, 1.2)]),
                rng.uniform(0.1, 0.3),
            )
            for _ in range(n_extra)
        ]
        shade = _uniform(rng, c.table_shade)
        tint = rng.uniform(-1, 1, 3) * c.table_tint
        fixture = rng.uniform(-1, 1, 3) * np.array([1.0, 1.0, 0.0]) * c.calibration_fixture_mm / 1000.0
        way, axis = rng.normal(size=3), rng.normal(size=3)
        told_offset = way / np.linalg.norm(way) * c.calibration_error_mm / 1000.0
        told_rotation = axis / np.linalg.norm(axis) * np.deg2rad(c.calibration_error_deg)
        return CellDraw(
            cam_pos, cam_rot, fovy, d / np.linalg.norm(d), extra, shade + tint, fixture, told_offset, told_rotation
        )

    def miscalibrate(self, T: np.ndarray, cell: CellDraw) -> np.ndarray:
        """T_world_cam as a miscalibration of ``calibration_error_mm/deg`` tells it (T itself when both are 0)."""
        if not (self.cfg.calibration_error_mm or self.cfg.calibration_error_deg):
            return T
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, rotvec_quat(cell.told_rotation))
        out = T.copy()
        out[:3, :3] = T[:3, :3] @ R.reshape(3, 3)
        out[:3, 3] = T[:3, 3] + cell.told_offset
        return out

    def draw_pick(self, rng: np.random.Generator, n_boxes: int, cell: CellDraw) -> PickDraw:
        c = self.cfg
        u = rng.random(13 + 6 * n_boxes)  # every uniform of the pick in one call (a call costs more than a draw)

        def span(i, lo_hi):
            return float(lo_hi[0] + (lo_hi[1] - lo_hi[0]) * u[i])

        sym = 2.0 * u - 1.0
        light, ambient, kelvin = span(0, c.light_scale), span(1, c.ambient_scale), span(2, c.color_temp_k)
        vib_pos = sym[3:6] * c.camera_vibration_mm / 1000.0
        vib_rot = np.deg2rad(sym[6:9] * c.camera_vibration_deg)
        exposure = span(9, c.exposure)
        wb = np.array([1.0 + sym[10] * c.white_balance, 1.0, 1.0 + sym[11] * c.white_balance])
        seal = span(12, c.seal)
        box = sym[13:].reshape(n_boxes, 6)
        size = box[:, :3] * c.pack_size_mm / 1000.0
        mass = 1.0 + box[:, 3] * c.pack_mass
        friction = 1.0 + box[:, 4] * c.pack_friction
        lo, hi = c.label_variants
        variant = np.minimum(lo + ((box[:, 5] + 1.0) / 2.0 * (hi - lo + 1)).astype(np.int64), hi)
        sensor_seed = int(rng.integers(2**63))
        pos = cell.camera_pos + vib_pos
        rot = cell.camera_rot + vib_rot
        summary = {
            **neutral_summary(),
            "light_scale": light,
            "ambient_scale": ambient,
            "color_temp_k": kelvin,
            "light_dir_deg": float(np.degrees(np.arccos(np.clip(-cell.light_dir[2], -1, 1)))),
            "extra_lights": float(len(cell.extra_lights)),
            "table_shade": float(np.mean(cell.table_rgb)),
            "camera_mount_mm": float(np.linalg.norm(cell.camera_pos) * 1000),
            "camera_mount_deg": float(np.degrees(np.linalg.norm(cell.camera_rot))),
            "camera_offset_mm": float(np.linalg.norm(pos) * 1000),
            "camera_tilt_deg": float(np.degrees(np.linalg.norm(rot))),
            "fovy_deg": (self._base["cam_fovy"] if self._base else 35.0) + cell.fovy_delta,
            "exposure": exposure,
            "white_balance_red": float(wb[0]),
            "white_balance_blue": float(wb[2]),
            "rgb_noise": float(c.rgb_noise),
            "depth_sigma_mm": float(c.depth_noise * 0.7**2 * 1000),
            "seal": seal,
        }
        return PickDraw(
            light, ambient, kelvin, pos, rot, exposure, wb, size, mass, friction, variant, seal, sensor_seed, summary
        )

    # ------------------------------------------------------------------------------------------ the model
    def remember(self, m: mujoco.MjModel, cam_id: int, table_geom: int, suction_actuator: int) -> None:
        """Store the compiled values the draws are applied to (once per compiled model)."""
        self._cam, self._table, self._act = cam_id, table_geom, suction_actuator
        self._base = {
            "cam_pos": m.cam_pos[cam_id].copy(),
            "cam_quat": m.cam_quat[cam_id].copy(),
            "cam_fovy": float(m.cam_fovy[cam_id]),
            "light_diffuse": m.light_diffuse.copy(),
            "light_specular": m.light_specular.copy(),
            "light_dir": m.light_dir.copy(),
            "head_ambient": m.vis.headlight.ambient.copy(),
            "head_diffuse": m.vis.headlight.diffuse.copy(),
            "table_rgba": m.geom_rgba[table_geom].copy(),
            "gain": float(m.actuator_gainprm[suction_actuator, 0]),
        }

    @property
    def remembered(self) -> bool:
        return self._base is not None

    def nominal_lights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(main light diffuse, head light ambient, head light diffuse) as compiled: no pick's level or colour."""
        b = self._base
        return b["light_diffuse"][0].copy(), b["head_ambient"].copy(), b["head_diffuse"].copy()

    def mounted_camera(self, cell: CellDraw | None) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion) of the camera as mounted in ``cell``: its mounting error, no pick's vibration."""
        b = self._base
        if cell is None:
            return b["cam_pos"].copy(), b["cam_quat"].copy()
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, b["cam_quat"], rotvec_quat(cell.camera_rot))
        return b["cam_pos"] + cell.camera_pos, q

    def apply_cell(self, m: mujoco.MjModel, cell: CellDraw, n_main_lights: int) -> None:
        """Camera fovy, light fixtures and the table's colour of this cell."""
        b = self._base
        m.cam_fovy[self._cam] = b["cam_fovy"] + cell.fovy_delta
        m.light_dir[:n_main_lights] = cell.light_dir
        m.light_active[n_main_lights:] = 0
        for k, (pos, _) in enumerate(cell.extra_lights):
            i = n_main_lights + k
            if i < m.nlight:
                m.light_pos[i] = pos
                m.light_active[i] = 1
        rgba = b["table_rgba"].copy()
        rgba[:3] = np.clip(rgba[:3] + cell.table_rgb, 0.02, 0.98)
        m.geom_rgba[self._table] = rgba

    def apply_pick(self, m: mujoco.MjModel, cell: CellDraw, pick: PickDraw, n_main_lights: int) -> None:
        """Camera pose, light levels and colour, and the cup's seal of this pick."""
        b = self._base
        m.cam_pos[self._cam] = b["cam_pos"] + pick.camera_pos
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, b["cam_quat"], rotvec_quat(pick.camera_rot))
        m.cam_quat[self._cam] = q
        tint = kelvin_rgb(pick.color_temp_k)
        m.light_diffuse[:n_main_lights] = b["light_diffuse"][:n_main_lights] * pick.light_scale * tint
        for k, (_, level) in enumerate(cell.extra_lights):
            i = n_main_lights + k
            if i < m.nlight:
                m.light_diffuse[i] = level * pick.light_scale * tint
                m.light_specular[i] = 0.02
        m.vis.headlight.ambient[:] = b["head_ambient"] * pick.ambient_scale
        m.vis.headlight.diffuse[:] = b["head_diffuse"] * pick.ambient_scale
        m.actuator_gainprm[self._act, 0] = b["gain"] * pick.seal

    # ------------------------------------------------------------------------------------------ the sensor
    def _noise(self, rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
        """``n`` float32 draws (``normal``: standard normal, ``uniform``: [0, 1)) as a slice of a fixed bank at an
        offset drawn from ``rng``: ~20x cheaper than fresh draws per pixel, and as reproducible (one bank per size,
        seeded by (kind, size), so what one image size draws never depends on which sizes came before)."""
        banks = self.__dict__.setdefault("_banks", {})
        bank = banks.get((kind, n))
        if bank is None:
            gen = np.random.default_rng([7, len(kind), n])
            size = max(1 << 20, 2 * n)
            bank = gen.standard_normal(size, dtype=np.float32) if kind == "normal" else gen.random(size, np.float32)
            banks[(kind, n)] = bank
        start = int(rng.integers(len(bank) - n))
        return bank[start : start + n]

    def sense_rgb(
        self, rgb: np.ndarray, pick: PickDraw, rng: np.random.Generator | None = None, window: bool = False
    ) -> np.ndarray:
        """The picture as the camera's RGB sensor gives it: exposure and white balance (a gain per channel, rounded
        and saturated at 255), then Gaussian noise rounded to whole levels (saturating at 0 and 255). ``window``: a
        window of the full sensor (any size): its noise comes from one bank shared by all window sizes."""
        rng = rng if rng is not None else np.random.default_rng(pick.sensor_seed)
        gain = pick.exposure * pick.white_balance
        levels = np.arange(256, dtype=np.float64)
        lut = np.stack([np.clip(np.rint(levels * g), 0, 255) for g in gain], axis=-1).astype(np.uint8)
        img = cv2.LUT(np.ascontiguousarray(rgb), lut.reshape(256, 1, 3))
        if self.cfg.rgb_noise > 0:
            up, down = self._level_noise(WINDOW_NOISE_VALUES // 2 if window else img.size)
            start = int(rng.integers(len(up) - img.size))
            img = cv2.add(img, up[start : start + img.size].reshape(img.shape))
            img = cv2.subtract(img, down[start : start + img.size].reshape(img.shape))
        return img

    def _level_noise(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The RGB noise bank of images of ``n`` values in whole levels, as its positive and negative parts (uint8,
        for saturating adds); one per size, as :meth:`_noise`."""
        banks = self.__dict__.setdefault("_levels", {})
        if n not in banks:
            gen = np.random.default_rng([7, 1, n])
            noise = np.rint(gen.standard_normal(max(1 << 20, 2 * n)) * self.cfg.rgb_noise)
            banks[n] = (np.clip(noise, 0, 255).astype(np.uint8), np.clip(-noise, 0, 255).astype(np.uint8))
        return banks[n]

    def sense(self, rgb: np.ndarray, depth: np.ndarray, pick: PickDraw) -> tuple[np.ndarray, np.ndarray]:
        """The camera's picture and depth map as its sensors give them: (rgb uint8, depth float32 m, 0 = invalid)."""
        c = self.cfg
        rng = np.random.default_rng(pick.sensor_seed)
        out_rgb = self.sense_rgb(rgb, pick, rng)
        z = depth.astype(np.float32, copy=True)
        H, W = z.shape
        if c.depth_scale_std > 0:
            k = 1.0 / c.depth_scale_std**2
            scale = float(rng.gamma(k, 1.0 / k))
            z *= np.float32(scale)
            pick.summary["depth_scale"] = scale
        if c.depth_correlated_m > 0:
            grid = rng.normal(0.0, c.depth_correlated_m, (8, 8)).astype(np.float32)
            z += cv2.resize(grid, (W, H), interpolation=cv2.INTER_LINEAR)
        if c.depth_noise > 0:
            z += self._noise(rng, z.size, "normal").reshape(H, W) * (np.float32(c.depth_noise) * z * z)
        if c.depth_quantum_m > 0:
            q = np.float32(c.depth_quantum_m)
            z = np.rint(z / q) * q
        invalid = np.zeros((H, W), bool)
        if c.depth_edge_dropout > 0:
            grad = cv2.morphologyEx(depth, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
            edge = grad > 0.005  # a step of > 5 mm within a pixel: a pack's rim
            invalid |= edge & (self._noise(rng, H * W, "uniform").reshape(H, W) < c.depth_edge_dropout)
        if c.depth_dark_dropout > 0:
            lum = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            invalid |= (lum < 40) & (self._noise(rng, H * W, "uniform").reshape(H, W) < c.depth_dark_dropout)
        lo, hi = c.depth_holes
        n_holes = int(rng.integers(lo, hi + 1)) if hi > 0 else 0
        if n_holes:
            mask = np.zeros((H, W), np.uint8)
            for _ in range(n_holes):
                centre = (int(rng.integers(W)), int(rng.integers(H)))
                axes = (int(rng.integers(2, 7)), int(rng.integers(2, 7)))
                cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
            invalid |= mask.astype(bool)
        z[invalid] = 0.0
        pick.summary["depth_invalid"] = float(invalid.mean())
        return out_rgb, z
