"""The gantry: a Cartesian x/y/z + yaw suction picker above the pick table (the kind automated pharmacies use).

It is driven at C speed: position servos, ``ctrl`` written between ``mj_step(nstep=N)`` chunks; robosuite's
per-substep Python controllers are never run, so it supports the task's fast reset. Its horizontal travel above
everything is not simulated (the carriage is placed above the pose at travel height): it cannot change the
outcome and costs most of the physics time.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel
from robosuite.robots import register_robot_class

from pharmapick.sim.executor import GraspExecutor, PickTask, descent, lift_profile
from pharmapick.sim.models import ASSETS
from pharmapick.sim.robots.spec import RobotSpec
from pharmapick.sim.workspace import Workspace


@register_robot_class("FixedBaseRobot")
class Gantry(ManipulatorModel):
    """robosuite model of the gantry (``assets/gantry.xml``), carrying the suction gripper."""

    arms = ["right"]

    def __init__(self, idn=0):
        super().__init__(os.path.join(ASSETS, "gantry.xml"), idn=idn)

    @property
    def default_base(self):
        return "NullMount"

    @property
    def default_gripper(self):
        return {"right": "SuctionGripper"}

    @property
    def default_controller_config(self):
        return {"right": "default_gantry"}

    @property
    def init_qpos(self):
        # Parked: far corner, high, so the overhead camera does not see it.
        return np.array([-0.38, 0.38, 0.50, 0.0])

    @property
    def base_xpos_offset(self):
        return {
            "table": lambda table_length: (0.0, 0.0, 0.0),
            "empty": (0.0, 0.0, 0.0),
            "bins": (0.0, 0.0, 0.0),
        }

    @property
    def top_offset(self):
        return np.array((0, 0, 0.6))

    @property
    def _horizontal_radius(self):
        return 0.1

    @property
    def arm_type(self):
        return "single"


class GantryExecutor(GraspExecutor):
    """Drives the gantry's x/y/z/yaw position servos and the suction actuator directly."""

    descend_speed = 0.25  # m/s
    lift_speed = 0.5  # m/s (a gentle lift: a fast one shakes off-centre boxes loose)
    lift_accel = 4.0  # m/s^2
    approach_clearance = 0.012  # the descent starts this far above the requested height (m)

    def __init__(self, env: PickTask, workspace: Workspace):
        super().__init__(env, workspace)
        m = self.m
        robot = env.robots[0]
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.robot_joints]
        self.joint_qpos = [m.jnt_qposadr[j] for j in jids]
        self.joint_dof = [m.jnt_dofadr[j] for j in jids]
        self.joint_range = m.jnt_range[jids]
        names = [m.actuator(i).name for i in range(m.nu)]
        self.act = [names.index(f"{robot.robot_model.naming_prefix}act_{a}") for a in ("x", "y", "z", "yaw")]
        self.base_pos = m.body(robot.robot_model.naming_prefix + "base").pos.copy()
        self.base_pos = np.array([0.0, 0.0, env.table_z]) if not np.any(self.base_pos) else self.base_pos
        self.tip = self._measure_tip()
        self.park_q = np.asarray(robot.robot_model.init_qpos, dtype=float)

    def _measure_tip(self) -> float:
        """Hand-to-pad-face distance, measured on the compiled model (pads face down)."""
        m = self.m
        d = mujoco.MjData(m)  # scratch data: the live state stays untouched
        mujoco.mj_forward(m, d)
        hand = m.body(self.env.robots[0].robot_model.naming_prefix + "right_hand").id
        pad_bottom = min(d.geom_xpos[g][2] - _half_height(m, g) for g in self.cup.pad_geoms)
        return float(d.xpos[hand][2] - pad_bottom)

    def _set_q(self, q: np.ndarray) -> None:
        for k in range(4):
            self.d.qpos[self.joint_qpos[k]] = q[k]
            self.d.qvel[self.joint_dof[k]] = 0.0
            self.d.ctrl[self.act[k]] = q[k]

    def park(self) -> None:
        """Parked pose (far corner, high), suction off."""
        self._set_q(self.park_q)
        self.cup.command(0.0)

    def joint_targets(self, pose: np.ndarray) -> np.ndarray:
        """Joint values (x, y, z, yaw) that put the pad face at `pose`."""
        x, y, z, yaw = pose
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # the cup footprint is symmetric under 180 degrees
        return np.array([x - self.base_pos[0], y - self.base_pos[1], z - self.base_pos[2] + self.tip, yaw])

    def in_workspace(self, pose: np.ndarray) -> bool:
        """Over the table (see :class:`~pharmapick.sim.workspace.Workspace`) and within the x/y/z joint ranges."""
        q = self.joint_targets(pose)
        in_range = all(self.joint_range[k, 0] <= q[k] <= self.joint_range[k, 1] for k in range(3))
        return bool(self.workspace.contains(self.env.table, pose) and in_range)

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        m, d, cup = self.m, self.d, self.cup
        dt = m.opt.timestep * self.chunk
        q = self.joint_targets(pose)
        # Approach: the carriage arrives above the pose with the cup just clear of the target height and of
        # every box under the cup's footprint, then descends.
        clear = max(pose[2] + self.approach_clearance, self._tops_under(pose[:2]) + 0.006)
        z_start = clear - self.base_pos[2] + self.tip
        self._set_q(np.array([q[0], q[1], z_start, q[3]]))
        cup.command(0.0)
        mujoco.mj_forward(m, d)
        contact = False
        for z_cmd in descent(z_start, q[2] - self.press_depth, self.descend_speed, dt):
            d.ctrl[self.act[2]] = z_cmd
            self._step(self.chunk)
            if cup.touch() > cup.contact_force:
                contact = True
                break
        contact = contact or cup.pads_touching()
        d.ctrl[self.act[2]] = d.qpos[self.joint_qpos[2]] - 0.002  # keep a light press while the vacuum builds
        cup.command(cup.vacuum_level())
        self._step(self.chunk)
        z0 = d.qpos[self.joint_qpos[2]]
        self._pick_z = float(z0)
        lift = lift_profile(z0, z0 + self.env.criteria.lift_height, self.lift_speed, self.lift_accel, dt)
        for k, z_cmd in enumerate(lift):
            d.ctrl[self.act[2]] = z_cmd
            if k % 2 == 0:  # re-check the seal every other chunk: a box that tips unseals and drops
                cup.command(cup.vacuum_level())
            self._step(self.chunk)
        return contact, self._judged_hold()

    def put_back(self) -> None:
        """Lower back to the height the lift started from, release the pack onto its place and rise clear."""
        m, d = self.m, self.d
        dt = m.opt.timestep * self.chunk
        z_cmd, z_goal = float(d.ctrl[self.act[2]]), self._pick_z + 0.001
        while z_cmd > z_goal:
            z_cmd = max(z_goal, z_cmd - self.descend_speed * dt)
            d.ctrl[self.act[2]] = z_cmd
            self._step(self.chunk)
        self._step(2 * self.chunk)  # let the pack come to rest on its place before the vacuum goes
        self.cup.command(0.0)
        self._step(5 * self.chunk)
        d.ctrl[self.act[2]] = z_goal + 0.05
        self._step(5 * self.chunk)

    can_carry = True
    carry_speed = 0.5  # m/s across the tote, a held pack (as the lift)
    carry_accel = 2.0  # m/s^2 (gentler than the lift's: a sideways jerk peels an off-centre seal)
    carry_clearance = 0.015  # the held pack passes this far above the highest other pack (m)

    def _carry(self, place: np.ndarray, slot: int) -> None:
        """Up clear of every other pack, across to ``place`` turning the pack to its yaw, down to just above the
        floor, suction off, and up clear (trapezoidal moves; the seal renewed every other chunk)."""
        m, d, env = self.m, self.d, self.env
        dt = m.opt.timestep * self.chunk
        body = env.pick.box_body[slot]
        tops = env.cell_model.box_tops()
        bottom = 2.0 * float(d.xpos[body][2]) - float(tops[slot])  # the held pack's lowest point (a box: symmetric)
        q = np.array([d.ctrl[a] for a in self.act], dtype=float)
        pad_z = q[2] + self.base_pos[2] - self.tip
        hang = pad_z - bottom
        others = env.pick.present & (np.arange(len(tops)) != slot)
        floor = env.table_z
        travel = max(float(tops[others].max()) if others.any() else floor, floor) + hang + self.carry_clearance
        self._servo_path(q, np.array([q[0], q[1], max(q[2], travel - self.base_pos[2] + self.tip), q[3]]), dt)
        # The pack's centre and yaw relative to the cup's axis: the cup turns by what the pack must turn.
        q = np.array([d.ctrl[a] for a in self.act], dtype=float)
        offset = d.xpos[body][:2] - (q[:2] + self.base_pos[:2])
        turn = (place[2] - float(env.cell_model.box_yaws()[slot]) + np.pi / 2) % np.pi - np.pi / 2
        c, s = np.cos(turn), np.sin(turn)
        cup_xy = place[:2] - np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])
        yaw = q[3] + turn
        lo, hi = self.joint_range[3] if self.joint_range[3, 1] > self.joint_range[3, 0] else (-np.inf, np.inf)
        yaw = yaw - np.pi if yaw > hi else yaw + np.pi if yaw < lo else yaw  # a box is the same turned 180 degrees
        across = np.array([cup_xy[0] - self.base_pos[0], cup_xy[1] - self.base_pos[1], q[2], yaw])
        self._servo_path(q, across, dt)
        down = across.copy()
        down[2] = floor + hang + 0.003 - self.base_pos[2] + self.tip
        self._servo_path(across, down, dt, speed=self.descend_speed)
        self._step(2 * self.chunk)
        self.cup.command(0.0)
        self._step(5 * self.chunk)
        d.ctrl[self.act[2]] = down[2] + 0.05
        self._step(5 * self.chunk)

    def _servo_path(self, q0: np.ndarray, q1: np.ndarray, dt: float, speed: float | None = None) -> None:
        """Drive the joints from ``q0`` to ``q1`` along a straight line at a trapezoidal speed (the cup's x, y, z
        path length; yaw in proportion), renewing the seal every other chunk."""
        length = float(np.linalg.norm(q1[:3] - q0[:3]))
        if length <= 0.0 and q1[3] == q0[3]:
            return
        speed = self.carry_speed if speed is None else speed
        path = lift_profile(0.0, max(length, 1e-6), speed, self.carry_accel, dt)
        for k, s in enumerate(path):
            q = q0 + (q1 - q0) * (s / max(length, 1e-6))
            for j, a in enumerate(self.act):
                self.d.ctrl[a] = q[j]
            if k % 2 == 0:
                self.cup.command(self.cup.vacuum_level())
            self._step(self.chunk)
        self._step(self.chunk)


def _half_height(m, g: int) -> float:
    return float(m.geom_size[g][0] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else m.geom_size[g][2])


def _base_over_table(robot_model: ManipulatorModel, table_z: float, table_length: float) -> tuple[float, ...]:
    """The gantry's frame stands on the table top, centred on it."""
    return (0.0, 0.0, table_z)


GANTRY = RobotSpec(
    name="gantry",
    model="Gantry",
    executor=GantryExecutor,
    base_xpos=_base_over_table,
    fast_reset=True,
)
