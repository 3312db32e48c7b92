"""The cell's MuJoCo model: what the task adds to robosuite's MJCF (the table, the cameras, the lamps, the tote and
the box slots) and, once compiled, the ids of its parts and the boxes' geometry now.

Slots are compiled once at the catalogue's envelope size and re-dressed per episode
(:class:`~pharmapick.sim.cell.placement.ScenePlacement`): MuJoCo's per-body collision bounding volumes (bvh_aabb)
are computed at compile time, so they must cover every drug a slot is later dressed as.
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import new_element

from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.models import DrugBox  # also registers the suction gripper
from pharmapick.sim.scenes import TOTE_WALL_M, SceneConfig, footprints, stack_closure
from pharmapick.sim.state import PickState

CODE_CAMERAS = ("overhead", "overhead_hires", "scanner")
PARKED_PACKS_M = (6.0, -3.0, 0.5)
"""Where a dispensed pack of a scene that persists waits (world x, y, z; m): far outside every camera's view."""
PARKED_PITCH_M = 0.3
"""Parked packs lie this far apart along y (m)."""
"""With printed codes: the overhead camera, its full-resolution sensor read by windows, and the interlock's scanner."""


def _robot_prefixes(robots):
    """Name prefixes of the robots' bodies: each robot model's, its mount's and its grippers'."""
    for r in robots:
        yield r.robot_model.naming_prefix
        base = r.robot_model.base  # its mount (the Panda's pedestal; the gantry's NullMount has no geoms)
        if base is not None:
            yield base.naming_prefix
        for gripper in r.gripper.values():
            yield gripper.naming_prefix


class CellModel:
    """The cell's part of the MJCF (:meth:`build`) and of the compiled model (:meth:`bind`): ids, and the boxes now."""

    def __init__(self, cfg: CellConfig, scene: SceneConfig, pick: PickState, codes: bool) -> None:
        self.cfg, self.scene, self.pick, self.codes = cfg, scene, pick, codes
        self.m: mujoco.MjModel | None = None
        """The compiled model (None before :meth:`bind`)."""
        self.d: mujoco.MjData | None = None
        """The live data of the compiled model."""
        self.boxes: list[DrugBox] = []
        self._warnings0 = 0
        self._col_flags: dict[int, tuple[int, int]] | None = None

    # ----------------------------------------------------------------------------------------- MJCF
    def build(self, robots: list) -> ManipulationTask:
        """The task's MJCF: robosuite's ``robots`` (placed for the cell) on the table arena with the cell."""
        table, cfg, catalogue = self.pick.table, self.cfg, self.pick.catalogue
        arena = TableArena(table_full_size=table.full_size, table_offset=table.offset)
        arena.set_origin([0, 0, 0])
        arena.worldbody.append(
            new_element(
                "camera",
                name="overhead",
                pos=f"{table.offset[0]} {table.offset[1]} {table.top_z + float(cfg.camera_above_table)}",
                quat="1 0 0 0",
                fovy=f"{float(cfg.camera_fovy)}",
            )
        )
        big = np.max([d.size_mm for d in catalogue.drugs], axis=0) + 2 * cfg.randomization.pack_size_mm
        for k in range(cfg.randomization.extra_lights[1]):  # lamps a cell may have; each cell switches some on
            arena.worldbody.append(
                new_element(
                    "light", name=f"extra_light{k}", pos="0 0 2", dir="0 0 -1", directional="false", active="false"
                )
            )
        envelope = replace(catalogue[0], name="envelope", size_mm=tuple(float(v) for v in big), mass_g=100.0)
        if self.scene.layout == "tote":
            self._add_tote(arena)
        self.boxes = [DrugBox(f"box{i}", envelope, codes=self.codes) for i in range(self.scene.n_boxes)]
        if self.codes:  # cameras placed per read
            for name in CODE_CAMERAS[1:]:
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
        return ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[r.robot_model for r in robots], mujoco_objects=self.boxes
        )

    def _add_tote(self, arena) -> None:
        """The tote's four walls (static boxes on the table, around the scene's centre)."""
        table = self.pick.table
        (lx, ly), (t, h) = self.scene.tote_size, TOTE_WALL_M
        cx = table.offset[0] + float(np.mean(self.scene.x_range))
        cy = table.offset[1] + float(np.mean(self.scene.y_range))
        z = table.top_z + h / 2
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

    # ----------------------------------------------------------------------------------------- compiled model
    def bind(self, sim, robots: list) -> bool:
        """Take robosuite's compiled ``sim`` (set up for the cell, its ids looked up); False: already bound to it."""
        m = sim.model._model
        if self.m is m:
            return False  # robosuite calls this on every reset; the compiled model has not changed
        self.m, self.d = m, sim.data._data
        self._col_flags = None
        if self.cfg.physics_timestep is not None:
            m.opt.timestep = self.cfg.physics_timestep
        # Only the table top shows in the overhead view: plain table material (textures are expensive in
        # software rendering) and floor, walls and legs moved out of the camera's geom group.
        # The robot (arm or gantry, its mount and gripper) is parked out of the view at every capture: its meshes
        # leave the camera's group too (drawing the Panda's cost ~10 ms a picture for no pixel).
        robot_prefixes = tuple(_robot_prefixes(robots))
        table_rgba = tuple(self.cfg.table_rgba)
        for g in range(m.ngeom):
            name = m.geom(g).name
            if m.geom_group[g] == 1 and (name == "floor" or name.startswith(("wall_", "table_leg"))):
                m.geom_group[g] = 2
            if m.geom_group[g] == 1 and m.body(m.geom_bodyid[g]).name.startswith(robot_prefixes):
                m.geom_group[g] = 2
            if name == "table_visual":
                m.geom_matid[g] = -1
                m.geom_rgba[g] = table_rgba
        # Soft, even lighting: the default headlight plus the arena light saturate light-coloured packs.
        m.vis.headlight.ambient[:] = 0.35
        m.vis.headlight.diffuse[:] = 0.35
        m.vis.headlight.specular[:] = 0.0
        m.light_diffuse[:] = 0.45
        m.light_specular[:] = 0.05
        # Implicit-in-velocity integration of the servo and contact damping: with explicit Euler the suction
        # cup and a light box chatter (adhesion pulls, contact pushes) and held boxes rock and tilt.
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        self.pick.box_body = np.array([sim.model.body_name2id(b.root_body) for b in self.boxes])
        self.pick.gravity = float(np.linalg.norm(m.opt.gravity))
        self.box_qpos = [sim.model.get_joint_qpos_addr(b.joints[0])[0] for b in self.boxes]
        """Address of each slot's free joint in qpos, [N]."""
        self.box_qvel = [sim.model.get_joint_qvel_addr(b.joints[0])[0] for b in self.boxes]
        """Address of each slot's free joint in qvel, [N]."""
        self.box_dofs = np.concatenate([np.arange(a, a + 6) for a in self.box_qvel])
        self.box_geoms = [
            {
                "col": self.geom_id(f"{b.naming_prefix}g0"),
                "vis": self.geom_id(f"{b.naming_prefix}g0_vis"),
                "label": self.geom_id(f"{b.naming_prefix}label_visual"),
                "stripe": self.geom_id(f"{b.naming_prefix}stripe_visual"),
            }
            for b in self.boxes
        ]
        """Each slot's geoms by role: col(lision), vis(ual), label, stripe (and code_top, code_bottom with codes)."""
        if self.codes:
            for b, geoms in zip(self.boxes, self.box_geoms, strict=True):
                geoms["code_top"] = self.geom_id(f"{b.naming_prefix}code_top")
                geoms["code_bottom"] = self.geom_id(f"{b.naming_prefix}code_bottom")
            self.code_textures = [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, f"{b.naming_prefix}code") for b in self.boxes
            ]
            self.code_cams = {name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) for name in CODE_CAMERAS}
        # geom id -> slot + 1 (0 = not a box) for instance segmentation.
        self.geom_slot = np.zeros(m.ngeom + 1, dtype=np.int64)
        for i, b in enumerate(self.pick.box_body):
            self.geom_slot[:-1][m.geom_bodyid == b] = i + 1
        self.n_main_lights = m.nlight - self.cfg.randomization.extra_lights[1]
        """The arena's own lights (the cell's extra lamps come after them)."""
        return True

    # ----------------------------------------------------------------------------------------- packs leaving
    def remove_slot(self, slot: int) -> None:
        """Take slot ``slot``'s pack out of the scene (dispensed): its body parked far from the cell, weightless
        (gravity compensated) and touching nothing, at rest; :meth:`return_slots` puts every slot back in play."""
        self._freeze(slot)
        a = self.box_qpos[slot]
        self.d.qpos[a : a + 7] = (*PARKED_PACKS_M, 1.0, 0.0, 0.0, 0.0)
        self.d.qpos[a + 1] += PARKED_PITCH_M * slot
        self.pick.present[slot] = False

    def return_slots(self) -> None:
        """Every slot's pack in play again (a new scene): collisions and weight restored."""
        if self._col_flags is not None:
            for slot in range(self.scene.n_boxes):
                self._thaw(slot)
        self.pick.present = np.ones(self.scene.n_boxes, bool)

    def grounded(self, held_body: int = -1) -> np.ndarray:
        """Which slots' packs rest on something that stands (the table, the tote, the world), [N] bool, from the
        contacts now: touching it, or touching a pack that does, and so on. The cup's sealed pack (``held_body``)
        passes nothing on: a pack riding on it is carried with it, one leaning on it with an end in the tote is not."""
        slot_of = {int(b): i for i, b in enumerate(self.pick.box_body)}
        ground, touching = self._contacts(slot_of)
        held = slot_of.get(int(held_body), -1)
        if held >= 0:
            ground[held] = False
        frontier = list(np.flatnonzero(ground))
        while frontier:
            i = frontier.pop()
            for j in touching[i]:
                if not ground[j] and j != held:
                    ground[j] = True
                    frontier.append(j)
        return ground

    def touching(self, slot: int) -> list[int]:
        """The slots whose packs touch slot ``slot``'s pack now (MuJoCo's contacts), in slot order."""
        return sorted(self._contacts({int(b): i for i, b in enumerate(self.pick.box_body)})[1][slot])

    def _contacts(self, slot_of: dict[int, int]) -> tuple[np.ndarray, list[set[int]]]:
        """From the contacts now: which slots' packs touch something that stands (the table, the tote, the world;
        [N] bool) and, per slot, the slots whose packs touch it."""
        m, d = self.m, self.d
        n = len(self.pick.box_body)
        ground = np.zeros(n, bool)
        touching: list[set[int]] = [set() for _ in range(n)]
        pairs = []
        if d.ncon:
            bodies = (m.geom_bodyid[d.contact.geom1].tolist(), m.geom_bodyid[d.contact.geom2].tolist())
            pairs = list(zip(*bodies, strict=True))
        for b1, b2 in pairs:
            s1, s2 = slot_of.get(b1), slot_of.get(b2)
            if s1 is not None and s2 is not None:
                touching[s1].add(s2)
                touching[s2].add(s1)
            elif s1 is not None and m.body_weldid[b2] == 0:
                ground[s1] = True
            elif s2 is not None and m.body_weldid[b1] == 0:
                ground[s2] = True
        return ground, touching

    def hold_far(self, xy: np.ndarray, radius: float) -> list[int]:
        """Hold still the packs in play farther than ``radius`` (m) from ``xy`` (their footprint's bounding circle)
        and not lying on or under one within it (:func:`~pharmapick.sim.scenes.stack_closure`): weightless and
        touching nothing, at rest; returns their slots for :meth:`release_held`."""
        pick = self.pick
        pos = self.d.xpos[pick.box_body]
        half_diag = np.linalg.norm(pick.slot_size[:, :2], axis=1) / 2
        near = np.linalg.norm(pos[:, :2] - np.asarray(xy)[None, :2], axis=1) < radius + half_diag
        polys = footprints(pos, pick.slot_size, self.box_yaws())
        live = stack_closure(near & pick.present, polys) | ~pick.present
        held = [int(i) for i in np.flatnonzero(~live)]
        for slot in held:
            self._freeze(slot)
        return held

    def release_held(self, held: list[int]) -> None:
        """The packs :meth:`hold_far` held take part in the physics again, at rest where they were."""
        for slot in held:
            self._thaw(slot)
            v = self.box_qvel[slot]
            self.d.qvel[v : v + 6] = 0.0

    def _freeze(self, slot: int) -> None:
        """Slot ``slot``'s pack weightless (gravity compensated), touching nothing and at rest."""
        m = self.m
        if self._col_flags is None:  # the compiled collision flags, once: every thaw restores them
            self._col_flags = {g: (int(m.geom_contype[g]), int(m.geom_conaffinity[g])) for g in self._slot_geoms()}
        for g in self._slot_geoms(slot):
            m.geom_contype[g] = m.geom_conaffinity[g] = 0
        m.body_gravcomp[self.pick.box_body[slot]] = 1.0
        v = self.box_qvel[slot]
        self.d.qvel[v : v + 6] = 0.0

    def _thaw(self, slot: int) -> None:
        """Slot ``slot``'s pack weighs and collides again (:meth:`_freeze` undone)."""
        for g in self._slot_geoms(slot):
            self.m.geom_contype[g], self.m.geom_conaffinity[g] = self._col_flags[g]
        self.m.body_gravcomp[self.pick.box_body[slot]] = 0.0

    def _slot_geoms(self, slot: int | None = None) -> list[int]:
        """The geoms of slot ``slot``'s body (every slot's: None)."""
        bodies = self.pick.box_body if slot is None else [self.pick.box_body[slot]]
        return [int(g) for b in bodies for g in np.flatnonzero(self.m.geom_bodyid == b)]

    def geom_id(self, name: str) -> int:
        """The compiled model's id of geom ``name`` (-1: none)."""
        return mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, name)

    # ----------------------------------------------------------------------------------------- the boxes now
    def box_tops(self) -> np.ndarray:
        """World z of each box's highest point, [N]."""
        d, m = self.d, self.m
        tops = []
        for i, b in enumerate(self.pick.box_body):
            g = self.box_geoms[i]["col"]
            R = d.xmat[b].reshape(3, 3)
            half = m.geom_size[g]
            tops.append(d.xpos[b][2] + np.abs(R[2]) @ half)
        return np.array(tops)

    def box_state(self) -> dict:
        """Ground truth per slot: drug index, world pose (x, y, z, qw, qx, qy, qz) and full size (m)."""
        d, pick = self.d, self.pick
        pose = np.concatenate([d.xpos[pick.box_body], d.xquat[pick.box_body]], axis=1)
        size = pick.slot_size.copy()
        return {
            "drug": np.array(pick.slot_drugs),
            "pose": pose,
            "size": size,
            "target_slot": pick.target_slot,
        }

    def box_yaws(self) -> np.ndarray:
        """Each slot's yaw (rad) now: the angle of the box's long (x) axis in the table plane."""
        xaxis = self.d.xmat[self.pick.box_body].reshape(-1, 3, 3)[:, :, 0]
        return np.arctan2(xaxis[:, 1], xaxis[:, 0])

    # ----------------------------------------------------------------------------------------- physics health
    def mark_warnings(self) -> None:
        """Count MuJoCo's warnings from now on (:meth:`warnings_since_mark`)."""
        self._warnings0 = self._warning_total()

    def warnings_since_mark(self) -> int:
        """MuJoCo warnings raised since :meth:`mark_warnings`."""
        return self._warning_total() - self._warnings0

    def _warning_total(self) -> int:
        return int(np.asarray(self.d.warning.number).sum())
