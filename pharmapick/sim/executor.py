"""Grasp executors: turn a world grasp pose (x, y, z, yaw) into one physical suction-pick attempt.

An attempt approaches above the pose at a safe travel height, descends until the cup touches something (or the
target depth plus a small press is reached), switches suction on, lifts by ``criteria.lift_height`` and holds.
Then it judges the outcome: success needs the requested drug lifted >= ``min_lift``, hanging within
``max_tilt_deg`` and the cup's normal-force sensor above ``min_force`` (force alone misleads: a box hanging by
one edge can read a large force). Lifting any other drug is a mis-pick (a dispensing error).

The gantry is driven at C speed: position servos, ``ctrl`` written between ``mj_step(nstep=N)`` chunks. Its
horizontal travel above everything is not simulated (the carriage is placed above the pose at travel height):
it cannot change the outcome and costs most of the physics time. The Panda goes through robosuite's OSC
controller and ``env.step`` for every motion, as in the paper's arm setting.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

REASONS = (
    "success",
    "no_contact",
    "missed_box",
    "not_lifted",
    "tilted",
    "weak_force",
    "wrong_drug",
    "out_of_workspace",
    "unstable_physics",
    "invalid_action",
    "perception_failed",
)
REASON_CODE = {r: i for i, r in enumerate(REASONS)}


@dataclass
class GraspOutcome:
    """What one attempt did; `reason` is one of REASONS."""

    success: bool
    reason: str
    mispick: bool = False
    lifted_slot: int = -1
    lift_height: float = 0.0
    tilt_deg: float = 0.0
    force: float = 0.0
    contact: bool = False
    pose: list = field(default_factory=list)
    sim_time: float = 0.0

    @property
    def reward(self) -> float:
        """+1 on success, -1 otherwise (the paper's force-feedback reward)."""
        return 1.0 if self.success else -1.0


class _Unstable(Exception):
    pass


class SuctionExecutor:
    """Shared sensing and bookkeeping of one suction attempt; subclasses implement the robot's motion."""

    contact_force = 0.5  # touch reading that counts as contact during the descent (N)
    press_depth = 0.006  # how far below the requested contact height the cup is pushed (m)
    leak_level = 0.1  # vacuum left when the lip does not seal (fraction of full suction)
    seal_gap = 0.002  # a pad seals when it is this close to a face ...
    seal_normal = 0.9  # ... whose normal is within ~25 degrees of the cup axis

    def __init__(self, env):
        self.env = env
        m = env._mj_model
        self.m, self.d = m, env.sim.data._data
        robot = env.robots[0]
        names = [m.actuator(i).name for i in range(m.nu)]
        gripper = robot.gripper["right"]
        self.suction = names.index(gripper.actuators[0])
        touch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.sensors[2])
        self.touch_adr = m.sensor_adr[touch]
        force = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.sensors[0])
        self.force_adr = m.sensor_adr[force]
        # The wrist load cell carries the gripper's own weight: tare it off so it reads the held load.
        cup_root = m.body(gripper.root_body).id
        self.tare = float(m.body_subtreemass[cup_root] * np.linalg.norm(m.opt.gravity))
        self.pad_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p) for p in gripper.important_geoms["pads"]}
        self.cup_body = m.body(gripper.naming_prefix + "cup").id
        self._is_pad = np.zeros(m.ngeom, dtype=bool)
        self._is_pad[list(self.pad_geoms)] = True
        self.touched_body = -1  # first body the cup sealed on during the current attempt
        if -1 in self.pad_geoms:
            raise RuntimeError(f"suction pad geoms not found: {gripper.important_geoms['pads']}")

    def park(self) -> None:
        """Put the robot where the overhead camera does not see it, suction off."""
        raise NotImplementedError

    def in_workspace(self, pose: np.ndarray) -> bool:
        """True when the robot can reach the pose above the table."""
        raise NotImplementedError

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        """Approach, descend, suction on, lift, hold; returns (cup touched something, force after the lift)."""
        raise NotImplementedError

    def execute(self, pose: np.ndarray) -> GraspOutcome:
        """One grasp attempt at world pose (x, y, z, yaw)."""
        env = self.env
        if pose.shape != (4,) or not np.isfinite(pose).all():
            return GraspOutcome(False, "invalid_action", pose=np.asarray(pose).tolist())
        if not self.in_workspace(pose):
            return GraspOutcome(False, "out_of_workspace", pose=pose.tolist())
        t0 = self.d.time
        self.touched_body = -1
        try:
            contact, force = self._attempt(pose)
        except _Unstable:
            mujoco.mj_resetData(self.m, self.d)
            mujoco.mj_forward(self.m, self.d)
            env._warnings0 = env._warning_count()
            return GraspOutcome(False, "unstable_physics", pose=pose.tolist())
        out = judge(env, contact, force)
        out.pose = pose.tolist()
        out.sim_time = float(self.d.time - t0)
        return out

    def _check(self) -> None:
        d = self.d
        if not np.isfinite(d.qacc).all() or self.env._warning_count() > self.env._warnings0:
            raise _Unstable
        if np.abs(d.qvel).max() > 500.0:
            raise _Unstable

    def _touch(self) -> float:
        return float(self.d.sensordata[self.touch_adr])

    def load(self) -> float:
        """Normal force along the cup axis read by the wrist load cell, minus the gripper's weight (N)."""
        fz = float(self.d.sensordata[self.force_adr + 2])
        return abs(fz) - self.tare

    def _pads_touching(self) -> bool:
        d = self.d
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1 in self.pad_geoms or c.geom2 in self.pad_geoms) and c.dist < 0.001:
                return True
        return False

    def seal(self) -> tuple[int, int]:
        """(number of pads sealed on one box face, that box's body id or -1)."""
        d, m = self.d, self.m
        if d.ncon == 0:
            return 0, -1
        con = d.contact
        g1, g2 = con.geom1, con.geom2
        pad1, pad2 = self._is_pad[g1], self._is_pad[g2]
        sel = (pad1 | pad2) & (np.asarray(con.dist) < self.seal_gap)
        if not sel.any():
            return 0, -1
        axis = d.xmat[self.cup_body].reshape(3, 3)[:, 2]
        normal_ok = np.abs(con.frame[:, :3] @ axis) > self.seal_normal
        sel &= normal_ok
        if not sel.any():
            return 0, -1
        pads = np.where(pad1, g1, g2)[sel]
        bodies = m.geom_bodyid[np.where(pad1, g2, g1)[sel]]
        best, count = -1, 0
        for b in np.unique(bodies):
            n = len(np.unique(pads[bodies == b]))
            if n > count:
                best, count = int(b), n
        return count, best

    def _vacuum(self, on: bool) -> None:
        """Suction command with the seal model: full vacuum only while every pad seals on one face.

        A real cup whose lip hangs over a rim or an edge leaks and holds almost nothing; MuJoCo's adhesion
        would pull with full force through any single contact, so the executor scales it by the seal.
        """
        if not on:
            self.d.ctrl[self.suction] = 0.0
            return
        n, body = self.seal()
        if body >= 0 and self.touched_body < 0:
            self.touched_body = body
        self.d.ctrl[self.suction] = 1.0 if n == len(self.pad_geoms) else self.leak_level

    def release(self, steps: int = 100) -> None:
        """Switch the suction off and let physics run (a held box drops)."""
        self.d.ctrl[self.suction] = 0.0
        mujoco.mj_step(self.m, self.d, nstep=steps)


class GantryExecutor(SuctionExecutor):
    """Drives the gantry's x/y/z/yaw position servos and the suction actuator directly."""

    descend_speed = 0.25  # m/s
    lift_speed = 0.5  # m/s (a gentle lift: a fast one shakes off-centre boxes loose)
    lift_accel = 4.0  # m/s^2
    approach_clearance = 0.012  # the descent starts this far above the requested height (m)
    hold_chunks = 3
    chunk = 10  # physics steps between control updates

    def __init__(self, env):
        super().__init__(env)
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
        pad_bottom = min(d.geom_xpos[g][2] - _half_height(m, g) for g in self.pad_geoms)
        return float(d.xpos[hand][2] - pad_bottom)

    def _set_q(self, q: np.ndarray) -> None:
        for k in range(4):
            self.d.qpos[self.joint_qpos[k]] = q[k]
            self.d.qvel[self.joint_dof[k]] = 0.0
            self.d.ctrl[self.act[k]] = q[k]

    def park(self) -> None:
        """Parked pose (far corner, high), suction off."""
        self._set_q(self.park_q)
        self.d.ctrl[self.suction] = 0.0

    def _step(self, n: int) -> None:
        mujoco.mj_step(self.m, self.d, nstep=n)
        self._check()

    def joint_targets(self, pose: np.ndarray) -> np.ndarray:
        """Joint values (x, y, z, yaw) that put the pad face at `pose`."""
        x, y, z, yaw = pose
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # the cup footprint is symmetric under 180 degrees
        return np.array([x - self.base_pos[0], y - self.base_pos[1], z - self.base_pos[2] + self.tip, yaw])

    def in_workspace(self, pose: np.ndarray) -> bool:
        """True when the gantry can reach the pose above the table."""
        env = self.env
        hx, hy = env.table_full_size[0] / 2, env.table_full_size[1] / 2
        x, y, z = pose[:3]
        q = self.joint_targets(pose)
        inside_table = abs(x - env.table_offset[0]) <= hx - 0.02 and abs(y - env.table_offset[1]) <= hy - 0.02
        in_range = all(self.joint_range[k, 0] <= q[k] <= self.joint_range[k, 1] for k in range(3))
        return bool(inside_table and in_range and env.table_z - 0.005 <= z <= env.table_z + 0.30)

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        m, d = self.m, self.d
        dt = m.opt.timestep * self.chunk
        q = self.joint_targets(pose)
        # Approach: the carriage arrives above the pose with the cup just clear of the target height and of
        # every box under the cup's footprint, then descends.
        clear = max(pose[2] + self.approach_clearance, self._tops_under(pose[:2]) + 0.006)
        z_start = clear - self.base_pos[2] + self.tip
        self._set_q(np.array([q[0], q[1], z_start, q[3]]))
        d.ctrl[self.suction] = 0.0
        mujoco.mj_forward(m, d)
        z_cmd, z_goal = z_start, q[2] - self.press_depth
        contact = False
        for _ in range(int((z_start - z_goal) / (self.descend_speed * dt)) + 6):
            z_cmd = max(z_goal, z_cmd - self.descend_speed * dt)
            d.ctrl[self.act[2]] = z_cmd
            self._step(self.chunk)
            if self._touch() > self.contact_force:
                contact = True
                break
        contact = contact or self._pads_touching()
        d.ctrl[self.act[2]] = d.qpos[self.joint_qpos[2]] - 0.002  # keep a light press while the vacuum builds
        self._vacuum(True)
        self._step(self.chunk)
        z0 = d.qpos[self.joint_qpos[2]]
        z_top = z0 + self.env.criteria.lift_height
        z_cmd, v = z0, 0.0
        k = 0
        while z_cmd < z_top:  # trapezoidal velocity profile: a jerk-free lift does not tear the box off
            v = min(self.lift_speed, v + self.lift_accel * dt, np.sqrt(2 * self.lift_accel * (z_top - z_cmd)) + 1e-3)
            z_cmd = min(z_top, z_cmd + v * dt)
            d.ctrl[self.act[2]] = z_cmd
            if k % 2 == 0:  # re-check the seal every other chunk: a box that tips unseals and drops
                self._vacuum(True)
            self._step(self.chunk)
            k += 1
        forces = []
        for _ in range(self.hold_chunks):  # hold, reading the load cell
            self._step(self.chunk)
            forces.append(self.load())
        self._vacuum(True)
        return contact, float(np.mean(forces[len(forces) // 2 :]))

    def _tops_under(self, xy: np.ndarray) -> float:
        """Highest box top within the cup's reach of `xy` (the table if none)."""
        env = self.env
        tops = env_box_tops(env)
        pos = self.d.xpos[env.box_body][:, :2]
        radius = np.linalg.norm(env.box_sizes()[:, :2], axis=1) / 2 + 0.02
        near = np.linalg.norm(pos - xy, axis=1) < radius
        return float(tops[near].max()) if near.any() else env.table_z


def _half_height(m, g: int) -> float:
    return float(m.geom_size[g][0] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else m.geom_size[g][2])


def env_box_tops(env) -> np.ndarray:
    """World z of each box's highest point."""
    d, m = env.sim.data._data, env._mj_model
    tops = []
    for i, b in enumerate(env.box_body):
        g = env.box_geoms[i]["col"]
        R = d.xmat[b].reshape(3, 3)
        half = m.geom_size[g]
        tops.append(d.xpos[b][2] + np.abs(R[2]) @ half)
    return np.array(tops)


def judge(env, contact: bool, force: float) -> GraspOutcome:
    """Classify the attempt from the boxes' rise and attitude and the cup's force reading."""
    d = env.sim.data._data
    pos = d.xpos[env.box_body]
    up = d.xmat[env.box_body].reshape(-1, 3, 3)[:, :, 2]
    rise = pos[:, 2] - env.rest_pos[:, 2]
    tilt = np.degrees(np.arccos(np.clip(np.sum(up * env.rest_up, axis=1), -1.0, 1.0)))
    crit = env.criteria
    lifted = np.flatnonzero(rise >= crit.min_lift)
    target_drug = env.slot_drugs[env.target_slot]
    ok_slots = (
        [i for i in range(len(env.slot_drugs)) if env.slot_drugs[i] == target_drug]
        if env.scene.identical
        else [env.target_slot]
    )
    wrong = [i for i in lifted if i not in ok_slots]
    right = [i for i in lifted if i in ok_slots]
    if wrong:
        i = int(wrong[np.argmax(rise[wrong])])
        return GraspOutcome(False, "wrong_drug", True, i, float(rise[i]), float(tilt[i]), force, contact)
    if right:
        i = int(right[np.argmax(rise[right])])
        common = (i, float(rise[i]), float(tilt[i]), force, contact)
        if tilt[i] > crit.max_tilt_deg:
            return GraspOutcome(False, "tilted", False, *common)
        if force < crit.min_force:
            return GraspOutcome(False, "weak_force", False, *common)
        return GraspOutcome(True, "success", False, *common)
    i = int(np.argmax(rise))
    if not contact:
        return GraspOutcome(False, "no_contact", False, -1, float(rise[i]), 0.0, force, contact)
    touched = executor_for(env).touched_body
    touched_box = bool(np.any(np.abs(rise) > 0.003)) or touched in set(env.box_body.tolist()) or _cup_touches_box(env)
    reason = "not_lifted" if touched_box else "missed_box"
    return GraspOutcome(False, reason, False, -1, float(max(rise[i], 0.0)), 0.0, force, contact)


def _cup_touches_box(env) -> bool:
    d, m = env.sim.data._data, env._mj_model
    boxes = set(env.box_body.tolist())
    ex = executor_for(env)
    for i in range(d.ncon):
        c = d.contact[i]
        if c.geom1 in ex.pad_geoms or c.geom2 in ex.pad_geoms:
            other = c.geom2 if c.geom1 in ex.pad_geoms else c.geom1
            if m.geom_bodyid[other] in boxes:
                return True
    return False


def executor_for(env):
    """The executor for env's robot (cached on the env)."""
    ex = getattr(env, "_executor", None)
    if ex is None or ex.d is not env.sim.data._data:  # robosuite may rebuild the sim (hard reset)
        name = type(env.robots[0].robot_model).__name__
        if name == "Gantry":
            ex = GantryExecutor(env)
        elif name == "Panda":
            from pharmapick.sim.panda import PandaExecutor

            ex = PandaExecutor(env)
        else:
            raise ValueError(f"no grasp executor for robot {name!r}; valid robots: Gantry, Panda")
        env._executor = ex
    return ex
