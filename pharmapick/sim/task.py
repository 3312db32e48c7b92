"""``PharmacyPick``: the robosuite suction-pick task (boxed drugs on a table, a suction robot, an overhead camera).

The model is compiled once (``hard_reset=False``, ~2 ms resets instead of ~200 ms): each reset re-dresses the
fixed box slots as the sampled drugs by writing their size, mass, inertia and colours into the compiled model,
places them, parks the robot out of the camera's view and lets the stack settle. One grasp attempt is one episode
(the paper's T = 1): see :meth:`PharmacyPick.execute_grasp`. What a reset sets up (which body is which slot, the
drugs, the requested slot, the resting poses, the criteria and the table) lives in one plain
:class:`~pharmapick.sim.state.PickState` (:attr:`PharmacyPick.pick`), handed down to the executor's judge and
interlock.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import asdict, replace

import cv2
import mujoco
import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import new_element

from pharmapick.gs1 import PackCode, datamatrix, read_codes
from pharmapick.sim.calibration import Calibration, CalibrationRig, rotation_error_deg
from pharmapick.sim.camera import OverheadCamera, geometric_segmentation, surface_height
from pharmapick.sim.catalogue import Catalogue, DrugSpec
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.executor import GraspExecutor
from pharmapick.sim.models import CODE_MODULE_M, CODE_TEXTURE_PX, DrugBox  # also registers the suction gripper
from pharmapick.sim.randomization import (
    CellDraw,
    LabelArt,
    PickDraw,
    RandomizationConfig,
    Randomizer,
    label_art,
    neutral_summary,
)
from pharmapick.sim.robots import RobotSpec, make_robot  # registers the gantry with robosuite
from pharmapick.sim.scenes import (
    STACKED_LAYOUTS,
    TOTE_WALL_M,
    SceneConfig,
    make_scene,
    sample_placement,
    uncovered_target,
)
from pharmapick.sim.state import PickState, TableGeometry

# Instance segmentation: a second render pass with segment colours ("render"), or from depth + true box poses
# ("geometric", ~10x cheaper, equal except on boundary pixels), or none.
SEGMENTATION_MODES = ("geometric", "render", "none")
CAMERA_SIDE_PX = (16, 2048)
"""The overhead camera's width and height may each lie in this range (pixels): the one declaration the config
schema (``env.camera_width``, ``env.camera_height``) and the task read."""
_STREAMS = {"interlock": 1, "randomization": 2, "stock": 3, "code_sensor": 4}
"""Per-episode random streams of the task besides the scene's (see :meth:`PharmacyPick.episode_generator`)."""
_CELL_KEY = 0xCE11
"""The per-seed cell streams are ``[seed, _CELL_KEY, k]``: a scene's is ``[seed, episode]`` and an episode's streams
``[seed, episode, purpose]``, so no episode index reaches them (numpy treats ``[s, 3]`` and ``[s, 3, 0]`` alike)."""
TOP_FACE_TOL_M = 0.004
"""A pixel shows a box's top face when it lies within this of the box's highest point (m)."""
_SETTLE_CHECK_STEPS = 10
"""The settle checks whether the boxes are at rest every this many physics steps."""
_REST_RIM_M = 0.05
"""A box's angular speed counts as this rim's speed at rest checks (m: about a pack's half diagonal)."""


CODE_PITCH_M = 0.00021
"""With printed codes, the overhead camera's full sensor resolves at least this on the table (m per pixel): its side
is :attr:`PharmacyPick.code_scale` times the picture's (8: 2048 x 2048 for the 256 x 256 picture of the default
cell; 12 for the tote's wider view). Perception detects on the picture and reads codes from windows of the full
sensor (:meth:`PharmacyPick.code_view`), as industrial cameras read out a region of interest."""
CODE_WINDOW_MAX = 1024
"""The largest code-camera window one read renders (pixels per side)."""
SCANNER_PITCH_M = 0.00022
"""The interlock scanner's pixel pitch on the held pack's bottom face (m): ~2.5 pixels per code module."""
SCANNER_PX_MAX = 896
"""The largest side of the scanner's picture (pixels)."""
SCANNER_GAP_M = 0.09
"""How far below the held pack's bottom face the interlock's scanner looks up from (m)."""
_SERIAL_DIGITS = np.array(list("0123456789"))
"""Serials are 12 random digits (as many manufacturers issue them): with them every generated pack's code is a 22 x 22
symbol, the square format GS1 Healthcare recommends."""
_LOG = logging.getLogger("pharmapick.calibration")

_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)


def _image_regions(pos, rot, half, K, T, shape, pad: int = 2) -> np.ndarray:
    """[N, 4] (v0, v1, u0, u1): the image rows and columns each box (centre ``pos`` [N, 3], rotation [N, 3, 3], half
    size [N, 3]) projects into through camera (K, T_world_cam), ``pad`` pixels wider, clipped to the image."""
    H, W = shape
    corners = pos[:, None, :] + np.einsum("nij,nkj->nki", rot, _CORNERS[None] * half[:, None, :])
    cam = (corners - T[:3, 3]) @ T[:3, :3]  # [N, 8, 3]
    uv = cam[..., :2] / np.maximum(cam[..., 2:], 1e-6) * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
    lo = np.floor(uv.min(1)).astype(int) - pad  # [N, 2] (u, v)
    hi = np.ceil(uv.max(1)).astype(int) + pad + 1
    return np.stack(
        [np.maximum(lo[:, 1], 0), np.minimum(hi[:, 1], H), np.maximum(lo[:, 0], 0), np.minimum(hi[:, 0], W)], axis=1
    )


@contextlib.contextmanager
def _quiet_robosuite():
    log = logging.getLogger("robosuite_logs")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def _robot_spec(robots) -> RobotSpec:
    """The registry entry for robosuite's ``robots`` argument (one robot: a spec, its name or model name)."""
    return make_robot(robots if isinstance(robots, str | RobotSpec) else list(robots)[0])


class PharmacyPick(ManipulationEnv):
    """Boxed medicines on a pick table under an overhead RGB-D camera, picked by a suction robot."""

    def __init__(
        self,
        robots: str | RobotSpec = "Gantry",
        scene: str | SceneConfig | dict = "multi_drug",
        catalogue: Catalogue | None = None,
        criteria: GraspCriteria | None = None,
        camera_width: int = 256,
        camera_height: int = 256,
        camera_height_above_table: float = 0.70,
        camera_fovy: float = 35.0,
        segmentation: str = "geometric",
        physics_timestep: float | None = 0.004,
        table_rgba=(0.30, 0.32, 0.35, 1.0),
        table_full_size=(0.8, 0.8, 0.05),
        table_offset=(0.0, 0.0, 0.8),
        seed: int | None = None,
        randomization: RandomizationConfig | dict | None = None,
        codes: bool | str = "auto",
        today: str = "2026-12-18",
        gripper_types="SuctionGripper",
        controller_configs=None,
        control_freq: int = 20,
        **kwargs,
    ):
        self.robot_spec = _robot_spec(robots)
        self._executor: GraspExecutor | None = None
        catalogue = catalogue if catalogue is not None else Catalogue()
        self.scene = make_scene(scene)
        self.scene.validate(catalogue)
        criteria = criteria or GraspCriteria()
        criteria.validate()
        table = TableGeometry(np.array(table_offset, dtype=float), table_full_size)
        self.pick = PickState(criteria, catalogue, table, slot_drugs=[0] * self.scene.n_boxes, today=str(today))
        """The episode's pick as the last reset set it up (what the executor's judge and interlock read)."""
        if codes not in ("auto", True, False):
            raise ValueError(f"codes must be auto, true or false, got {codes!r}")
        self.codes = catalogue.coded if codes == "auto" else bool(codes)
        """Each pack carries its GS1 DataMatrix (GTIN, expiry, batch, serial) on its top and bottom faces: on when
        every drug of the catalogue has a GTIN and lots (``catalogue=generated``)."""
        if self.codes and not catalogue.coded:
            raise ValueError("codes=true needs a catalogue whose drugs all have a GTIN and lots (catalogue=generated)")
        self.cam_w, self.cam_h = int(camera_width), int(camera_height)
        lo, hi = CAMERA_SIDE_PX
        if not (lo <= self.cam_w <= hi and lo <= self.cam_h <= hi):
            raise ValueError(f"camera size {self.cam_w}x{self.cam_h} outside {lo}..{hi} px")
        self.cam_above = float(camera_height_above_table)
        self.cam_fovy = float(camera_fovy)
        if segmentation not in SEGMENTATION_MODES:
            raise ValueError(f"unknown segmentation {segmentation!r}; valid: {', '.join(SEGMENTATION_MODES)}")
        self.segmentation_mode = segmentation
        # 4 ms (robosuite's default is 2 ms): the robots' servos and the suction contacts (implicitfast) are
        # stable, and the oracle success rate stays at 100% for both robots.
        self.physics_timestep = physics_timestep
        self.table_rgba = tuple(table_rgba)
        self.randomization = RandomizationConfig.from_any(randomization)
        self.randomizer = Randomizer(self.randomization) if self.randomization.active else None
        """None for the clean cell: nothing is drawn or written and the task is exactly the unrandomized one."""
        self.cell: CellDraw | None = None
        self.pick_draw: PickDraw | None = None
        self._cell_seed: int | None = None
        self._calibrations: dict = {}
        self._rig = None
        self.calibration = None
        """The calibration perception was last told (``calibration`` other than truth), with its error."""
        self.reseed(seed)
        self.camera: OverheadCamera | None = None
        self._last_capture: dict | None = None
        kwargs.setdefault("has_renderer", False)
        kwargs.setdefault("has_offscreen_renderer", False)
        kwargs.setdefault("use_camera_obs", False)
        kwargs.setdefault("hard_reset", False)
        kwargs.setdefault("ignore_done", True)
        kwargs.setdefault("horizon", 10_000)
        kwargs.setdefault("initialization_noise", None)
        if controller_configs is None and self.robot_spec.controller is not None:
            controller_configs = self.robot_spec.controller()
        super().__init__(
            robots=self.robot_spec.model,
            gripper_types=gripper_types,
            controller_configs=controller_configs,
            control_freq=control_freq,
            **kwargs,
        )

    # ----------------------------------------------------------------------------------------- model
    def _load_model(self):
        super()._load_model()
        robot_model = self.robots[0].robot_model
        robot_model.set_base_xpos(self.robot_spec.base_xpos(robot_model, self.table_z, self.table.full_size[0]))
        compensated = {robot_model.naming_prefix + name for name in self.robot_spec.gravity_compensated}
        for body in robot_model.worldbody.iter("body"):
            if body.get("name") in compensated:
                body.set("gravcomp", "1")
        for gripper in robot_model.grippers.values():
            if hasattr(gripper, "set_suction_gain"):
                gripper.set_suction_gain(self.criteria.suction_gain)
        arena = TableArena(table_full_size=self.table.full_size, table_offset=self.table.offset)
        arena.set_origin([0, 0, 0])
        arena.worldbody.append(
            new_element(
                "camera",
                name="overhead",
                pos=f"{self.table.offset[0]} {self.table.offset[1]} {self.table_z + self.cam_above}",
                quat="1 0 0 0",
                fovy=f"{self.cam_fovy}",
            )
        )
        # Slots are compiled at the catalogue's envelope size: MuJoCo's per-body collision bounding volumes
        # (bvh_aabb) are computed at compile time, so they must cover every drug a slot is later dressed as.
        big = np.max([d.size_mm for d in self.catalogue.drugs], axis=0) + 2 * self.randomization.pack_size_mm
        for k in range(self.randomization.extra_lights[1]):  # lamps a cell may have; each cell switches some on
            arena.worldbody.append(
                new_element(
                    "light", name=f"extra_light{k}", pos="0 0 2", dir="0 0 -1", directional="false", active="false"
                )
            )
        envelope = replace(self.catalogue[0], name="envelope", size_mm=tuple(float(v) for v in big), mass_g=100.0)
        if self.scene.layout == "tote":
            self._add_tote(arena)
        self.boxes = [DrugBox(f"box{i}", envelope, codes=self.codes) for i in range(self.scene.n_boxes)]
        if self.codes:  # the full-resolution sensor read by windows, and the interlock's scanner (placed per read)
            for name in ("overhead_hires", "scanner"):
                arena.worldbody.append(
                    new_element(
                        "camera",
                        name=name,
                        pos="0 0 1",
                        quat="1 0 0 0",
                        resolution="64 64",
                        sensorsize="0.01 0.01",
                        focal="0.01 0.01",
                        principal="0 0",
                    )
                )
        self.model = ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[r.robot_model for r in self.robots], mujoco_objects=self.boxes
        )

    def _add_tote(self, arena) -> None:
        """The tote's four walls (static boxes on the table, around the scene's centre)."""
        (lx, ly), (t, h) = self.scene.tote_size, TOTE_WALL_M
        cx = self.table.offset[0] + float(np.mean(self.scene.x_range))
        cy = self.table.offset[1] + float(np.mean(self.scene.y_range))
        z = self.table_z + h / 2
        walls = {
            "tote_wall_xp": ((cx + lx / 2 - t / 2, cy), (t / 2, ly / 2)),
            "tote_wall_xn": ((cx - lx / 2 + t / 2, cy), (t / 2, ly / 2)),
            "tote_wall_yp": ((cx, cy + ly / 2 - t / 2), (lx / 2, t / 2)),
            "tote_wall_yn": ((cx, cy - ly / 2 + t / 2), (lx / 2, t / 2)),
        }
        for name, ((x, y), (hx, hy)) in walls.items():
            arena.worldbody.append(
                new_element(
                    "geom",
                    name=name,
                    type="box",
                    pos=f"{x} {y} {z}",
                    size=f"{hx} {hy} {h / 2}",
                    rgba="0.55 0.6 0.68 1",
                    friction="0.6 0.005 0.0001",
                    group="1",
                )
            )

    def _robot_prefixes(self):
        """Name prefixes of the robots' bodies: each robot model's, its mount's and its grippers'."""
        for r in self.robots:
            yield r.robot_model.naming_prefix
            base = r.robot_model.base  # its mount (the Panda's pedestal; the gantry's NullMount has no geoms)
            if base is not None:
                yield base.naming_prefix
            for gripper in r.gripper.values():
                yield gripper.naming_prefix

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model._model
        if getattr(self, "_mj_model", None) is m:
            return  # robosuite calls this on every reset; the compiled model has not changed
        self._mj_model = m
        if self.physics_timestep is not None:
            # robosuite reads its timestep macro once; keep its step loop consistent with the model.
            m.opt.timestep = self.physics_timestep
            self.model_timestep = self.physics_timestep
        # Only the table top shows in the overhead view: plain table material (textures are expensive in
        # software rendering) and floor, walls and legs moved out of the camera's geom group.
        # The robot (arm or gantry, its mount and gripper) is parked out of the view at every capture: its meshes
        # leave the camera's group too (drawing the Panda's cost ~10 ms a picture for no pixel).
        robot_prefixes = tuple(self._robot_prefixes())
        for g in range(m.ngeom):
            name = m.geom(g).name
            if m.geom_group[g] == 1 and (name == "floor" or name.startswith(("wall_", "table_leg"))):
                m.geom_group[g] = 2
            if m.geom_group[g] == 1 and m.body(m.geom_bodyid[g]).name.startswith(robot_prefixes):
                m.geom_group[g] = 2
            if name == "table_visual":
                m.geom_matid[g] = -1
                m.geom_rgba[g] = self.table_rgba
        # Soft, even lighting: the default headlight plus the arena light saturate light-coloured packs.
        m.vis.headlight.ambient[:] = 0.35
        m.vis.headlight.diffuse[:] = 0.35
        m.vis.headlight.specular[:] = 0.0
        m.light_diffuse[:] = 0.45
        m.light_specular[:] = 0.05
        # Implicit-in-velocity integration of the servo and contact damping: with explicit Euler the suction
        # cup and a light box chatter (adhesion pulls, contact pushes) and held boxes rock and tilt.
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        self.pick.box_body = np.array([self.sim.model.body_name2id(b.root_body) for b in self.boxes])
        self.pick.gravity = float(np.linalg.norm(m.opt.gravity))
        self.box_qpos = [self.sim.model.get_joint_qpos_addr(b.joints[0])[0] for b in self.boxes]
        self.box_qvel = [self.sim.model.get_joint_qvel_addr(b.joints[0])[0] for b in self.boxes]
        self._box_dofs = np.concatenate([np.arange(a, a + 6) for a in self.box_qvel])

        def gid(name):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)

        self.box_geoms = [
            {
                "col": gid(f"{b.naming_prefix}g0"),
                "vis": gid(f"{b.naming_prefix}g0_vis"),
                "label": gid(f"{b.naming_prefix}label_visual"),
                "stripe": gid(f"{b.naming_prefix}stripe_visual"),
            }
            for b in self.boxes
        ]
        if self.codes:
            for b, geoms in zip(self.boxes, self.box_geoms, strict=True):
                geoms["code_top"] = gid(f"{b.naming_prefix}code_top")
                geoms["code_bottom"] = gid(f"{b.naming_prefix}code_bottom")
            self.code_textures = [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, f"{b.naming_prefix}code") for b in self.boxes
            ]
            self._code_cams = {
                name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
                for name in ("overhead", "overhead_hires", "scanner")
            }
        # geom id -> slot + 1 (0 = not a box) for instance segmentation.
        self.geom_slot = np.zeros(m.ngeom + 1, dtype=np.int64)
        for i, b in enumerate(self.box_body):
            self.geom_slot[:-1][m.geom_bodyid == b] = i + 1
        self.table_geoms = set(np.flatnonzero(m.geom_bodyid == self.sim.model.body_name2id("table")))
        self.n_main_lights = m.nlight - self.randomization.extra_lights[1]
        if self.randomizer is not None:
            suction = [i for i in range(m.nu) if m.actuator(i).name.endswith("suction")]
            cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "overhead")
            self.randomizer.remember(m, cam, gid("table_visual"), suction[0])
            self._cell_seed = None  # a new model: write the cell into it again

    # ----------------------------------------------------------------------------------------- reset
    def reseed(self, seed: int | None) -> None:
        """Reseed the scene generator and restart the episode count.

        Episode e's scene (drugs, poses, target) is drawn from ``default_rng([seed, e])``: it depends only on
        the seed and the episode index, so setting ``episode_index`` reproduces any episode (exact resume). A seed
        is a cell with its own stock: the serials it dispensed (:attr:`PickState.dispensed`) start empty (an
        evaluation seed's packs are the same packs each time it is evaluated, not copies of dispensed ones).
        """
        self.base_seed = int(np.random.SeedSequence(seed).entropy % (2**63)) if seed is None else int(seed)
        self.episode_index = 0
        self.pick.dispensed.clear()

    def dress_slot(
        self, slot: int, drug: DrugSpec, size_m=None, mass_kg: float | None = None, art: LabelArt | None = None
    ) -> None:
        """Write `drug`'s size, mass, inertia and colours into box slot `slot` of the compiled model (``size_m``,
        ``mass_kg``, ``art``: this pack's own where it differs from its SKU's, see sim/randomization.py)."""
        m = self._mj_model
        art = art or LabelArt()
        hx, hy, hz = (np.asarray(drug.size_m if size_m is None else size_m) / 2.0).tolist()
        g = self.box_geoms[slot]
        for k in ("col", "vis"):
            m.geom_size[g[k]] = (hx, hy, hz)
            m.geom_rbound[g[k]] = float(np.sqrt(hx * hx + hy * hy + hz * hz))
            m.geom_aabb[g[k]] = (0.0, 0.0, 0.0, hx, hy, hz)
        m.geom_rgba[g["vis"]] = (*(art.box_rgb or drug.color), 1.0)
        (fx, fy), (ox, oy) = art.label_frac, art.label_offset
        m.geom_pos[g["label"]] = (ox * hx, oy * hy, hz)
        m.geom_size[g["label"]] = (fx * hx, fy * hy, 0.00025)
        m.geom_rgba[g["label"]] = (*(art.label_rgb or drug.label_color), 1.0)
        sx, sy = art.stripe_frac
        m.geom_pos[g["stripe"]] = (0.0, art.stripe_y * hy, hz)
        m.geom_size[g["stripe"]] = (sx * hx, sy * hy, 0.0003)
        m.geom_rgba[g["stripe"]] = (*(art.stripe_rgb or drug.stripe_color), 1.0)
        b = self.box_body[slot]
        mass = drug.mass_kg if mass_kg is None else float(mass_kg)
        lx, ly, lz = 2 * hx, 2 * hy, 2 * hz
        m.body_mass[b] = mass
        m.body_inertia[b] = (
            mass / 12 * (ly**2 + lz**2),
            mass / 12 * (lx**2 + lz**2),
            mass / 12 * (lx**2 + ly**2),
        )

    def _reset_internal(self):
        super()._reset_internal()
        self._place_scene()

    def _place_scene(self) -> None:
        """Sample the episode's drugs and poses, dress the slots, park the robot and let the boxes settle."""
        m, d = self._mj_model, self.mj_data
        self.current_episode = self.episode_index
        rng = np.random.default_rng([self.base_seed, self.episode_index])
        self.episode_index += 1
        draw = self._draw_randomization()
        size_delta = None if draw is None else draw.size_delta
        placement = sample_placement(self.scene, self.catalogue, rng, self.table_z, size_delta=size_delta)
        sizes = np.array([self.catalogue[k].size_m for k in placement.drugs])
        if draw is not None:
            sizes = sizes + draw.size_delta
            self._dress_randomized(placement.drugs, sizes, draw)
            mujoco.mj_setConst(m, d)
            self._dressed = True
        elif placement.drugs != self.slot_drugs or not getattr(self, "_dressed", False):
            for i, drug in enumerate(placement.drugs):
                self.dress_slot(i, self.catalogue[drug])
            mujoco.mj_setConst(m, d)
            self._dressed = True
        self.pick.slot_drugs = list(placement.drugs)
        self._slot_sizes = sizes
        if self.codes:
            self._draw_stock()
            self.print_codes()
        self.pick.target_slot = placement.target_slot
        for i in range(self.scene.n_boxes):
            a = self.box_qpos[i]
            yaw = placement.yaws[i]
            d.qpos[a : a + 3] = placement.positions[i] + self.table.offset * np.array([1.0, 1.0, 0.0])
            d.qpos[a + 3 : a + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
            d.qvel[self.box_qvel[i] : self.box_qvel[i] + 6] = 0.0
        self.park_robot()
        self.settle(150 if self.scene.layout in STACKED_LAYOUTS else 10)
        if self.scene.layout in STACKED_LAYOUTS and self.scene.target == "random":
            # A request for a pack that a neighbour slid onto while settling goes to one nothing lies on.
            target = uncovered_target(self.target_slot, self.rest_pos, self._slot_sizes, self.box_yaws(), rng)
            self.pick.target_slot = target

    def cell_generator(self) -> np.random.Generator:
        """The generator of this seed's cell (the camera's mounting, the light fixtures, the table): fixed per seed."""
        return np.random.default_rng([self.base_seed, _CELL_KEY, 1])

    def _draw_randomization(self) -> PickDraw | None:
        """This episode's draws (the cell's first when the seed changed), written into the model; None: clean cell."""
        rz = self.randomizer
        if rz is None:
            self.pick_draw = None
            return None
        m = self._mj_model
        if self._cell_seed != self.base_seed:
            self.cell = rz.draw_cell(self.cell_generator(), self.table_z)
            rz.apply_cell(m, self.cell, self.n_main_lights)
            self._cell_seed = self.base_seed
        draw = rz.draw_pick(self.episode_generator("randomization"), self.scene.n_boxes, self.cell)
        rz.apply_pick(m, self.cell, draw, self.n_main_lights)
        self.pick.mass_spread = self.randomization.pack_mass
        self.pick_draw = draw
        return draw

    def _dress_randomized(self, drugs: list[int], sizes: np.ndarray, draw: PickDraw) -> None:
        m = self._mj_model
        for i, k in enumerate(drugs):
            drug = self.catalogue[k]
            art = label_art(
                drug.name,
                *(tuple(c) for c in (drug.color, drug.label_color, drug.stripe_color)),
                int(draw.label_variant[i]),
            )
            self.dress_slot(i, drug, size_m=sizes[i], mass_kg=drug.mass_kg * draw.mass_scale[i], art=art)
            g = self.box_geoms[i]["col"]
            if not hasattr(self, "_base_friction"):
                self._base_friction = m.geom_friction[g].copy()
            m.geom_friction[g] = self._base_friction * np.array([draw.friction_scale[i], 1.0, 1.0])

    def suction_gain(self) -> float:
        """The cup's holding force at full suction this pick (N): the criteria's, times this pick's seal quality."""
        gain = self.criteria.suction_gain
        return gain * self.pick_draw.seal if self.pick_draw is not None else gain

    def randomization_summary(self) -> dict[str, float]:
        """This episode's draws in :data:`~pharmapick.sim.randomization.DRAW_FIELDS` (the clean cell's values for
        ``none``)."""
        out = dict(self.pick_draw.summary) if self.pick_draw is not None else neutral_summary()
        if self.pick_draw is not None:
            out["target_label_variant"] = float(self.pick_draw.label_variant[self.pick.target_slot])
        out["told_error_mm"], out["told_error_deg"] = getattr(self, "_told_error", (0.0, 0.0))
        return out

    def settle(self, steps: int) -> None:
        """Let the boxes come to rest, for at most `steps` physics steps (checked every 10: see
        :attr:`SceneConfig.rest_speed`), and take their poses as the episode's resting ones (what
        :func:`~pharmapick.sim.outcomes.judge` measures rise and tilt against)."""
        m, d = self._mj_model, self.mj_data
        mujoco.mj_forward(m, d)
        tol, done = self.scene.rest_speed, 0
        while done < steps:
            n = min(_SETTLE_CHECK_STEPS, steps - done)
            mujoco.mj_step(m, d, nstep=n)
            done += n
            if tol > 0 and self._boxes_at_rest(tol):
                break
        self.settle_steps = done
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self.pick.rest_pos = d.xpos[self.box_body].copy()
        self.pick.rest_up = d.xmat[self.box_body].reshape(-1, 3, 3)[:, :, 2].copy()
        self._warnings0 = self._warning_total()
        self._last_capture = None

    def _boxes_at_rest(self, speed: float) -> bool:
        """Every box slower than `speed` (m/s), and its rim (angular speed x :data:`_REST_RIM_M`) too."""
        v = self.mj_data.qvel[self._box_dofs].reshape(-1, 6)
        return bool(np.abs(v[:, :3]).max() < speed and np.abs(v[:, 3:]).max() * _REST_RIM_M < speed)

    def episode_generator(self, purpose: str) -> np.random.Generator:
        """A random generator for one purpose (``interlock``: the load cell's noise) in the current episode, from
        (seed, episode index, purpose) only: a resumed run draws what an uninterrupted one would."""
        return np.random.default_rng([self.base_seed, self.current_episode, _STREAMS[purpose]])

    def reset(self):
        """robosuite reset; its controller loader warns about absent body parts on every reset: silence it."""
        with _quiet_robosuite():
            return super().reset()

    def fast_reset(self) -> None:
        """A new episode without robosuite's robot/controller/observable bookkeeping (~10x cheaper).

        Valid for robots whose spec allows it (both robots today: driven by writing actuator targets, they never run
        robosuite's controllers, which keep internal state); others take the full ``reset``. robosuite's
        observation dict is not refreshed here: read the scene through ``capture`` and ``box_state``.
        """
        if not self.robot_spec.fast_reset or not getattr(self, "_dressed", False):
            self.reset()
            return
        m, d = self._mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        self._place_scene()

    def park_robot(self) -> None:
        """Put the robot in its parked pose (out of the overhead camera's view), suction off."""
        self.executor.park()

    @property
    def executor(self) -> GraspExecutor:
        """The grasp executor of this task's robot (rebuilt when robosuite rebuilds the sim on a hard reset)."""
        if self._executor is None or self._executor.d is not self.mj_data:
            self._executor = self.robot_spec.make_executor(self)
        return self._executor

    @property
    def mj_model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model."""
        return self._mj_model

    @property
    def mj_data(self) -> mujoco.MjData:
        """The live MuJoCo data. robosuite's MjData wrapper offers the raw struct only as ``_data`` (robosuite reads
        it the same way everywhere); this property is the one place pharmapick does."""
        return self.sim.data._data

    def physics_warnings(self) -> int:
        """MuJoCo warnings raised since the episode started (or since :meth:`recover_physics`); > 0 means the
        integration went wrong and the running attempt cannot be trusted."""
        return self._warning_total() - self._warnings0

    def recover_physics(self) -> None:
        """Reset MuJoCo's state after a blow-up and restart the warning count (the next reset re-places the scene)."""
        m, d = self._mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        self._warnings0 = self._warning_total()

    def _warning_total(self) -> int:
        return int(np.asarray(self.mj_data.warning.number).sum())

    # ----------------------------------------------------------------------------------------- sensing
    def capture(self) -> dict:
        """The overhead picture: rgb, depth (m, 0 = invalid), segmentation (slot + 1, 0 = background), the
        intrinsics K and extrinsics T_world_cam that perception is told (see :meth:`told_camera`), and the true ones
        (``true_intrinsics``, ``true_extrinsics``: ground truth, for metrics).

        Under randomization rgb and depth are what the camera's sensors give (:meth:`Randomizer.sense`); the
        segmentation and :meth:`target_occluded` read the clean render and the true camera.
        """
        d = self.mj_data
        rgb, depth, geom_ids = self._ensure_camera().render(d, self.segmentation_mode == "render")
        K, T = self.camera.intrinsics, self.camera.extrinsics(d)
        if self.segmentation_mode == "render":
            seg = self.geom_slot[geom_ids]
        elif self.segmentation_mode == "geometric":
            rot = d.xmat[self.box_body].reshape(-1, 3, 3)
            seg = geometric_segmentation(depth, K, T, d.xpos[self.box_body], rot, self._slot_sizes / 2, self.table_z)
        else:
            seg = np.zeros(depth.shape, np.int64)
        self._last_capture = {"rgb": rgb, "depth": depth, "segmentation": seg, "intrinsics": K, "extrinsics": T}
        out = dict(self._last_capture, true_intrinsics=K, true_extrinsics=T)
        if self.randomizer is not None and self.pick_draw is not None:
            out["rgb"], out["depth"] = self.randomizer.sense(rgb, depth, self.pick_draw)
        out["intrinsics"], out["extrinsics"] = self.told_camera(K, T)
        told = out["extrinsics"]
        self._told_error = (
            float(np.linalg.norm(told[:3, 3] - T[:3, 3]) * 1000.0),
            rotation_error_deg(told[:3, :3], T[:3, :3]),
        )
        return out

    def told_camera(self, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera (K, T_world_cam) perception is told: the true one (``calibration: truth``), this cell's
        calibration (``estimate``: run once per cell, :class:`~pharmapick.sim.calibration.CalibrationRig`) or a
        calibration file's."""
        K, T = self._calibrated(K, T)
        if self.randomizer is not None and self.cell is not None:
            T = self.randomizer.miscalibrate(T, self.cell)
        return K, T

    def _calibrated(self, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mode = self.randomization.calibration
        if mode == "truth":
            return K, T
        key = self.base_seed if mode == "estimate" else mode
        if key not in self._calibrations:
            if mode == "estimate":
                if self._rig is None:
                    self._rig = CalibrationRig(self)
                fixture = self.cell.fixture if self.cell is not None else np.zeros(3)
                sensor = None
                if self.randomizer is not None and self.pick_draw is not None:
                    # The camera's noise on the calibration views, from the cell's stream (no pick's exposure).
                    rng = np.random.default_rng([self.base_seed, _CELL_KEY, 2])
                    draw = replace(self.pick_draw, exposure=1.0, white_balance=np.ones(3))
                    sensor = lambda rgb: self.randomizer.sense_rgb(rgb, draw, rng)  # noqa: E731
                calib = self._rig.calibrate(fixture, sensor)
            else:
                calib = Calibration.load(mode)
            if len(self._calibrations) > 1024:
                self._calibrations.clear()
            self._calibrations[key] = calib
            if calib.error:
                e = calib.error
                first = len(self._calibrations) == 1  # the task's own cell at INFO; an evaluation's many at DEBUG
                _LOG.log(
                    logging.INFO if first else logging.DEBUG,
                    "calibrated cell %d: %d views, %d corners, reprojection %.3f px; error %.2f mm, %.3f deg, focal %.2f%%",  # noqa: E501
                    self.base_seed,
                    calib.views,
                    calib.corners,
                    calib.reprojection_px,
                    e["position_mm"],
                    e["rotation_deg"],
                    e["focal_pct"],
                )
        calib = self._calibrations[key]
        self.calibration = calib
        return calib.intrinsics_for(self.cam_w, self.cam_h), calib.T_world_cam.copy()

    def target_occluded(self) -> bool:
        """True when, in the last picture, no box of the requested drug shows a spot of its top face where the
        cup's five pads all land (the requested pack is covered, or only a sliver or a side of it shows).

        Judged from the rendered (or geometric) segmentation and the true box tops, so every detector gets the same
        verdict; a spot fits when the top-face pixels around it reach the cup's pad circle in every direction.
        """
        return not self.pickable_slots(first=True)

    def pickable_slots(self, first: bool = False) -> list[int]:
        """The slots of the requested drug whose top face, in the last picture, shows a spot where the cup's five pads
        all land (``first``: stop at the first one). See :meth:`target_occluded`."""
        cap = self._last_capture if self._last_capture is not None else self.capture()
        depth, K, T = cap["depth"], cap["intrinsics"], cap["extrinsics"]
        seg = cap["segmentation"]
        targets = np.flatnonzero(np.array(self.slot_drugs) == self.target_drug)
        height = surface_height(depth, K, T)
        tops = self.box_tops()
        pads = self.executor.cup.pad_span
        found = []
        self._faces = {}  # the requested drug's visible top faces in this picture (FEFO's code visibility)
        for slot in targets:
            if self.segmentation_mode == "none":
                face = self._segmented_face(slot, depth, K, T)
            else:
                face = seg == slot + 1
            face &= height > tops[slot] - TOP_FACE_TOL_M
            if not face.any():
                continue
            self._faces[int(slot)] = face
            vs, us = np.nonzero(face)
            v0, v1, u0, u1 = vs.min(), vs.max() + 1, us.min(), us.max() + 1
            patch = np.pad(face[v0:v1, u0:u1].astype(np.uint8), 1)  # a border so the image edge counts as an edge
            inside = float(cv2.distanceTransform(patch, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).max())
            z = float(np.median(depth[face]))
            if inside >= pads * K[0, 0] / z:
                found.append(int(slot))
                if first:
                    break
        return found

    def fefo_verdict(self, lifted_slot: int, shows: dict[int, bool]) -> int:
        """Whether picking ``lifted_slot`` kept first-expiry-first-out among the pickable packs of the requested drug
        that are not expired (``shows``: each pickable slot, :meth:`pickable_slots`, and whether its code showed,
        :meth:`code_shows`, both before the attempt): 1 kept; 0 broken, an unexpired pack of an earlier expiry whose
        code showed could have been picked; 2 broken only by packs whose code did not show (covered: no camera above
        could read it); -1 it does not apply (no codes, another slot, one expiry)."""
        pickable = list(shows)
        if not self.codes or lifted_slot not in pickable:
            return -1
        today = self.pick.today
        expiry = {s: self.pack_code(s).expiry for s in pickable}
        fresh = sorted({e for e in expiry.values() if e >= today})
        if len(fresh) < 2:
            return -1
        mine = expiry[lifted_slot]
        earlier = [s for s in pickable if today <= expiry[s] < mine]
        if not earlier:
            return 1
        return 0 if any(shows[s] for s in earlier) else 2

    def code_shows(self, slot: int, share: float = 0.95) -> bool:
        """Whether at least ``share`` of slot's top code patch lies on its visible top face in the last picture (from
        the patch's true pose now: call it before the attempt moves anything; :meth:`pickable_slots` found the
        face)."""
        face = getattr(self, "_faces", {}).get(int(slot))
        cap = self._last_capture
        if face is None or cap is None:
            return False
        d, m = self.mj_data, self._mj_model
        g = self.box_geoms[slot]["code_top"]
        hx, hy, _ = m.geom_size[g]
        R = d.geom_xmat[g].reshape(3, 3)
        corners = (
            d.geom_xpos[g]
            + np.array([[sx * hx, sy * hy, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) @ R.T
        )
        K, T = cap["intrinsics"], cap["extrinsics"]
        cam = (corners - T[:3, 3]) @ T[:3, :3]
        uv = cam[:, :2] / cam[:, 2:] * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
        patch = np.zeros(face.shape, np.uint8)
        cv2.fillConvexPoly(patch, np.round(uv * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
        area = int(patch.sum())
        return area > 0 and int((patch.astype(bool) & face).sum()) >= share * area

    def _segmented_face(self, slot: int, depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
        """The pixels in which box ``slot`` is what the camera sees ([H, W] bool), segmented geometrically only where
        it projects and against only the boxes that project there (the ones that can cover it)."""
        d = self.mj_data
        pos, rot = d.xpos[self.box_body], d.xmat[self.box_body].reshape(-1, 3, 3)
        regions = _image_regions(pos, rot, self._slot_sizes / 2, K, T, depth.shape)
        v0, v1, u0, u1 = regions[slot]
        if v1 <= v0 or u1 <= u0:  # the box projects outside the picture: none of it is seen
            return np.zeros(depth.shape, bool)
        near = np.flatnonzero((regions[:, 0] < v1) & (regions[:, 1] > v0) & (regions[:, 2] < u1) & (regions[:, 3] > u0))
        sizes = self._slot_sizes[near] / 2
        seg = geometric_segmentation(depth, K, T, pos[near], rot[near], sizes, self.table_z, region=(v0, v1, u0, u1))
        return seg == int(np.flatnonzero(near == slot)[0]) + 1

    # ----------------------------------------------------------------------------------------- stock and codes
    def _draw_stock(self) -> None:
        """Each slot's stock lot (one of its drug's lots, uniformly) and serial, from the episode's stock stream."""
        rng = self.episode_generator("stock")
        lots = [int(rng.integers(len(self.catalogue[k].lots))) for k in self.pick.slot_drugs]
        serials = ["".join(rng.choice(_SERIAL_DIGITS, 12)) for _ in self.pick.slot_drugs]
        self.pick.slot_lots, self.pick.slot_serials = lots, serials
        self._code_reads = 0

    def pack_code(self, slot: int) -> PackCode | None:
        """What slot ``slot``'s printed code says (ground truth: what was printed), or None without codes."""
        if not self.codes:
            return None
        drug = self.catalogue[self.pick.slot_drugs[slot]]
        lot = drug.lots[self.pick.slot_lots[slot]]
        return PackCode(drug.gtin.zfill(14), lot.expiry, lot.batch, self.pick.slot_serials[slot])

    def print_codes(self) -> None:
        """Print each slot's GS1 DataMatrix: the symbol, with a 4-module quiet zone, drawn to fill the slot's
        code texture, and the code patches on its top and bottom faces shaped like the symbol (square, or oblong for
        a rectangular one; :data:`CODE_MODULE_M` per module, smaller where the face is small), near the face's +x
        end. The textures go to the cameras made so far."""
        m, (w, h) = self._mj_model, CODE_TEXTURE_PX
        for slot, tex in enumerate(self.code_textures):
            symbol = np.pad(datamatrix(self.pack_code(slot)), 3, constant_values=255)  # quiet zone: 4 modules
            image = cv2.resize(symbol, (w, h), interpolation=cv2.INTER_NEAREST)  # it maps whole onto the patch
            adr, n = m.tex_adr[tex], m.tex_nchannel[tex]
            m.tex_data[adr : adr + w * h * n] = np.repeat(image[::-1].reshape(-1), n)
            hx, hy, hz = self._slot_sizes[slot] / 2
            half_x, half_y = symbol.shape[1] * CODE_MODULE_M / 2, symbol.shape[0] * CODE_MODULE_M / 2
            fit = min(1.0, 0.9 * hx / half_x, 0.84 * hy / half_y)
            half_x, half_y = half_x * fit, half_y * fit
            x = max(0.0, hx - half_x - min(0.004, 0.1 * hx))
            g = self.box_geoms[slot]
            for key, z in (("code_top", hz), ("code_bottom", -hz)):
                m.geom_pos[g[key]] = (x, 0.0, z)
                m.geom_size[g[key]] = (half_x, half_y, 0.0004)
                m.geom_rbound[g[key]] = float(np.hypot(half_x, half_y))
            if self.camera is not None:
                self.camera.upload_texture(tex)

    @property
    def code_scale(self) -> int:
        """The full sensor's pixels per picture pixel (per side): enough for :data:`CODE_PITCH_M` on the table."""
        view = 2 * self.cam_above * np.tan(np.deg2rad(self.cam_fovy) / 2)  # the table's width in the picture (m)
        return int(np.ceil(view / self.cam_h / CODE_PITCH_M))

    def _ensure_camera(self) -> OverheadCamera:
        if self.camera is None:
            window = CODE_WINDOW_MAX if self.codes else 0
            self.camera = OverheadCamera(self._mj_model, "overhead", self.cam_w, self.cam_h, window_max=window)
        return self.camera

    def code_view(self, u0: int, v0: int, width: int, height: int, binning: int = 1) -> np.ndarray:
        """The window ``width`` x ``height`` whose top-left pixel is (u0, v0) of the overhead camera's full sensor
        (:attr:`code_scale` times the picture's pixels per side), read at 1/``binning`` of its resolution (the
        window and its corner then in binned pixels), as the sensor gives it (uint8 RGB): the overhead camera's pose
        and field of view, this pick's exposure and noise."""
        if not self.codes:
            raise ValueError("this cell prints no codes (catalogue=generated prints them)")
        width, height = int(min(width, CODE_WINDOW_MAX)), int(min(height, CODE_WINDOW_MAX))
        m, d, cams = self._mj_model, self.mj_data, self._code_cams
        over, hires = cams["overhead"], cams["overhead_hires"]
        scale = self.code_scale / max(1, int(binning))
        W, H = self.cam_w * scale, self.cam_h * scale
        pitch = 1e-5  # any pixel pitch: MuJoCo's intrinsics are lengths on the sensor
        focal = 0.5 * H / np.tan(np.deg2rad(m.cam_fovy[over]) / 2) * pitch
        m.cam_pos[hires], m.cam_quat[hires] = m.cam_pos[over], m.cam_quat[over]
        m.cam_resolution[hires] = (width, height)
        m.cam_sensorsize[hires] = (width * pitch, height * pitch)
        cu, cv = u0 + (width - 1) / 2 - (W - 1) / 2, v0 + (height - 1) / 2 - (H - 1) / 2
        m.cam_intrinsic[hires] = (focal, focal, cu * pitch, -cv * pitch)
        mujoco.mj_camlight(m, d)
        rgb = self._ensure_camera().render_view(d, hires, width, height)
        if self.randomizer is not None and self.pick_draw is not None:
            self._code_reads += 1  # a fresh noise stream per window, from 0 at each reset (_draw_stock)
            rng = np.random.default_rng(
                [self.base_seed, self.current_episode, _STREAMS["code_sensor"], self._code_reads]
            )
            rgb = self.randomizer.sense_rgb(rgb, self.pick_draw, rng, window=True)
        return rgb

    def scan_held(self, slot: int) -> PackCode | None:
        """The interlock's scanner: a picture of box ``slot``'s bottom face from :data:`SCANNER_GAP_M` below it,
        looking up, the pack alone in view (it is carried over the scanner), decoded; None when no code reads."""
        m, d = self._mj_model, self.mj_data
        cam = self._code_cams["scanner"]
        body = self.box_body[slot]
        R = d.xmat[body].reshape(3, 3)
        hx, hy, hz = self._slot_sizes[slot] / 2
        m.cam_pos[cam] = d.xpos[body] - np.array([0.0, 0.0, abs(R[2, 2]) * hz + SCANNER_GAP_M])
        m.cam_quat[cam] = (0.0, 1.0, 0.0, 0.0)  # looking up (+z), image x along world x
        reach = float(np.hypot(hx, hy)) + 0.01
        px = int(min(SCANNER_PX_MAX, np.ceil(2 * reach / SCANNER_PITCH_M)))
        pitch = 1e-5
        focal = 0.5 * px / (reach / SCANNER_GAP_M) * pitch
        m.cam_resolution[cam] = (px, px)
        m.cam_sensorsize[cam] = (px * pitch, px * pitch)
        m.cam_intrinsic[cam] = (focal, focal, 0.0, 0.0)
        mujoco.mj_camlight(m, d)
        rgb = self._ensure_camera().render_view(d, cam, px, px, only_body=int(body))
        codes = read_codes(rgb.mean(axis=2).astype(np.uint8))
        return codes[0] if codes else None

    def box_tops(self) -> np.ndarray:
        """World z of each box's highest point, [N]."""
        d, m = self.mj_data, self._mj_model
        tops = []
        for i, b in enumerate(self.box_body):
            g = self.box_geoms[i]["col"]
            R = d.xmat[b].reshape(3, 3)
            half = m.geom_size[g]
            tops.append(d.xpos[b][2] + np.abs(R[2]) @ half)
        return np.array(tops)

    def workspace_bounds(self) -> tuple[list[float], list[float]]:
        """(low, high) of a grasp pose (x, y, z, yaw) over the table; outside is a failed attempt."""
        return self.robot_spec.workspace.bounds(self.table)

    def box_sizes(self) -> np.ndarray:
        """Full size (m) of the box in each slot, [N, 3]."""
        return self._slot_sizes

    def box_state(self) -> dict:
        """Ground truth per slot: drug index, world pose (x, y, z, qw, qx, qy, qz) and full size (m)."""
        d = self.mj_data
        pose = np.concatenate([d.xpos[self.box_body], d.xquat[self.box_body]], axis=1)
        size = self._slot_sizes.copy()
        return {
            "drug": np.array(self.slot_drugs),
            "pose": pose,
            "size": size,
            "target_slot": self.target_slot,
        }

    def box_yaws(self) -> np.ndarray:
        """Each slot's yaw (rad) now: the angle of the box's long (x) axis in the table plane."""
        xaxis = self.mj_data.xmat[self.box_body].reshape(-1, 3, 3)[:, :, 0]
        return np.arctan2(xaxis[:, 1], xaxis[:, 0])

    # ----------------------------------------------------------------------------------------- the pick's state
    @property
    def catalogue(self) -> Catalogue:
        """The drugs a slot may hold."""
        return self.pick.catalogue

    @property
    def criteria(self) -> GraspCriteria:
        """When an attempt counts as a success, and what the interlock tolerates."""
        return self.pick.criteria

    @property
    def table(self) -> TableGeometry:
        """The pick table."""
        return self.pick.table

    @property
    def table_z(self) -> float:
        """World z of the table top (m)."""
        return self.pick.table.top_z

    @property
    def box_body(self) -> np.ndarray:
        """MuJoCo body id of each slot's box, [N]."""
        return self.pick.box_body

    @property
    def slot_drugs(self) -> list[int]:
        """Catalogue index of the drug in each slot, [N]."""
        return self.pick.slot_drugs

    @property
    def target_slot(self) -> int:
        """The slot of the requested pack."""
        return self.pick.target_slot

    @property
    def rest_pos(self) -> np.ndarray:
        """World position of each box once the scene settled, [N, 3]."""
        return self.pick.rest_pos

    @property
    def target_drug(self) -> int:
        """Catalogue index of the requested drug."""
        return self.pick.target_drug

    # ----------------------------------------------------------------------------------------- acting
    def execute_grasp(self, pose) -> dict:
        """Run one grasp attempt at world pose (x, y, z, yaw); returns the outcome (see GraspOutcome)."""
        return asdict(self.executor.execute(np.asarray(pose, dtype=float)))

    def reward(self, action=None):
        """Sparse task reward for robosuite's low-level `step`: 1 while the requested box is held up."""
        d = self.mj_data
        rise = d.xpos[self.box_body[self.target_slot], 2] - self.rest_pos[self.target_slot, 2]
        return float(rise > self.criteria.min_lift)

    def _check_success(self):
        return self.reward() > 0

    def close(self):
        if self._rig is not None:
            self._rig.close()
            self._rig = None
        if self.camera is not None:
            self.camera.close()
            self.camera = None
        super().close()
