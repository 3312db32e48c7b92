"""The Panda arm with the suction gripper: joint position servos driven from inverse kinematics (the paper's arm).

The arm's seven torque actuators are turned into position servos on the compiled model (stiffness ``kp``,
critically damped on each joint's armature, the torque limits kept as force limits) and its links are gravity
compensated, so its joints track targets written to ``ctrl`` between ``mj_step(nstep=N)`` chunks, at C speed, as the
gantry's servos do. Each control chunk's target comes from damped least-squares IK of the cup's site (position and
the cup axis pointing down at the requested yaw), warm-started from the last solution. The approach to the
pre-grasp pose above everything is not simulated (the arm is placed there, as the gantry's carriage is): it cannot
change the outcome. No robosuite controller runs during an attempt, so episodes take the task's fast reset.

robosuite still loads an OSC config with the robot (:func:`panda_controller_config`); nothing steps it: the controller
in Python at every 4 ms substep costs ~10x in attempts per second.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel
from scipy.spatial.transform import Rotation

from pharmapick.sim.executor import GraspExecutor, PickTask, descent, lift_profile
from pharmapick.sim.robots.spec import RobotSpec
from pharmapick.sim.workspace import Workspace

# Joint 1 turned by +90 degrees from robosuite's home pose: the arm waits beside the table, out of the view.
PARK_QPOS = np.array([np.pi / 2, np.pi / 16.0, 0.0, -np.pi / 2.0 - np.pi / 3.0, 0.0, np.pi - 0.2, np.pi / 4])
# A pose above the table centre, cup down: where IK starts when the arm comes out of its park.
READY_QPOS = np.array([0.0, np.pi / 16.0, 0.0, -np.pi / 2.0 - np.pi / 3.0, 0.0, np.pi - 0.2, np.pi / 4])


def panda_controller_config() -> dict:
    """robosuite's default Panda OSC_POSE, switched to absolute goals in the base frame (loaded with the robot;
    the executor drives the joints directly)."""
    cfg = load_composite_controller_config(robot="Panda")
    arm = cfg["body_parts"]["right"]
    arm.update(input_type="absolute", input_ref_frame="base", kp=300, damping_ratio=1.0, interpolation=None)
    return cfg


class PandaExecutor(GraspExecutor):
    """Approach, descend, suction and lift with the Panda's joints tracking IK targets as position servos."""

    descend_speed = 0.2  # m/s
    lift_speed = 0.25  # m/s: gentle, as the gantry's (a fast lift shakes off-centre boxes loose)
    lift_accel = 2.0  # m/s^2
    approach_clearance = 0.012  # the descent starts this far above the requested height (m)
    reach = 0.85  # comfortable reach from the shoulder (m)
    shoulder_height = 0.333  # shoulder joint above the base (m)
    kp = (4000.0, 4000.0, 4000.0, 4000.0, 1500.0, 1500.0, 1500.0)  # servo stiffness per joint (N m / rad)
    damping_ratio = 1.0  # of each servo, on its joint's armature (2 and 4 settle the load cell slower)
    # The arm sways after the lift: its load cell reads within 0.1 g of the final weight 0.33-0.39 s after the lift
    # ends (12 lifts of 15-110 g packs; the gantry's 0.28-0.30 s). After the judged hold (3 chunks, 0.12 s) this
    # settle puts the readings 0.40-0.50 s after the lift.
    weigh_settle_s = 0.28
    weigh_window_s = 0.1
    ik_iterations = 30
    ik_damping = 1e-3
    ik_tolerance = 2e-5  # m (and rad) of residual pose error at which IK stops

    def __init__(self, env: PickTask, workspace: Workspace):
        super().__init__(env, workspace)
        robot = env.robots[0]
        self.robot = robot
        m = self.m
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.robot_joints]
        self.joint_qpos = np.array([m.jnt_qposadr[j] for j in jids])
        self.joint_dof = np.array([m.jnt_dofadr[j] for j in jids])
        self.joint_range = m.jnt_range[jids].copy()
        base = robot.robot_model.naming_prefix + "base"
        self.base_pos = env.sim.data.get_body_xpos(base).copy()
        self.base_rot = env.sim.data.get_body_xmat(base).copy()
        self.site = robot.eef_site_id["right"]
        self.act = self._servo_actuators(jids)
        self._ik = mujoco.MjData(m)  # scratch data for IK: the live state stays untouched
        self._q = READY_QPOS.copy()
        self._held: tuple[np.ndarray, np.ndarray] | None = None

    def _servo_actuators(self, jids: list[int]) -> list[int]:
        """Turn the arm's torque motors into position servos (critically damped on each joint's armature, the motor's
        torque range as the force limit); returns the actuator ids. (The links are gravity compensated in the
        compiled model: :attr:`RobotSpec.gravity_compensated`.)"""
        m = self.m
        act = []
        for k, j in enumerate(jids):
            a = int(
                np.flatnonzero((m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT) & (m.actuator_trnid[:, 0] == j))[0]
            )
            kp = self.kp[k]
            kv = 2.0 * self.damping_ratio * np.sqrt(kp * m.dof_armature[m.jnt_dofadr[j]])
            if m.actuator_biastype[a] != mujoco.mjtBias.mjBIAS_AFFINE:
                m.actuator_forcerange[a] = m.actuator_ctrlrange[a]
                m.actuator_forcelimited[a] = 1
            m.actuator_gaintype[a] = mujoco.mjtGain.mjGAIN_FIXED
            m.actuator_gainprm[a, :3] = (kp, 0.0, 0.0)
            m.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[a, :3] = (0.0, -kp, -kv)
            m.actuator_ctrlrange[a] = m.jnt_range[j]
            m.actuator_ctrllimited[a] = 1
            act.append(a)
        return act

    def _set_q(self, q: np.ndarray) -> None:
        d = self.d
        d.qpos[self.joint_qpos] = q
        d.qvel[self.joint_dof] = 0.0
        d.ctrl[self.act] = q

    def park(self) -> None:
        """Beside the table (joint 1 at +90 degrees), suction off, the servos holding that pose."""
        self._set_q(PARK_QPOS)
        self._q = READY_QPOS.copy()
        self.cup.command(0.0)
        mujoco.mj_forward(self.m, self.d)

    def in_workspace(self, pose: np.ndarray) -> bool:
        """Over the table (see :class:`~pharmapick.sim.workspace.Workspace`) and within the arm's reach."""
        x, y, z = pose[:3]
        shoulder = self.base_pos + np.array([0.0, 0.0, self.shoulder_height])
        reach = np.linalg.norm(np.array([x, y, z + 0.1]) - shoulder)
        return bool(self.workspace.contains(self.env.table, pose) and reach < self.reach)

    # ------------------------------------------------------------------------------------------- motion
    @staticmethod
    def cup_rotation(yaw: float) -> np.ndarray:
        """World rotation of the cup's site: its axis pointing straight down, turned about world z by ``yaw``."""
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # the cup footprint is symmetric under 180 degrees
        return (Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)).as_matrix()

    def ik(self, target: np.ndarray, rot: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
        """Joint values putting the cup's site at ``target`` with rotation ``rot`` (damped least squares from
        ``q0``, default the last solution), clipped to the joint ranges."""
        m, d = self.m, self._ik
        q = (self._q if q0 is None else q0).copy()
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(self.ik_iterations):
            d.qpos[self.joint_qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            a, b = d.site_xmat[self.site].reshape(3, 3), rot
            # Orientation error: half the sum over the axes of (current axis x goal axis), written out per component
            # (exact direction, sin-scaled magnitude: enough for a warm-started solve).
            turn = 0.5 * np.array([a[1] @ b[2] - a[2] @ b[1], a[2] @ b[0] - a[0] @ b[2], a[0] @ b[1] - a[1] @ b[0]])
            err = np.concatenate([target - d.site_xpos[self.site], turn])
            if np.abs(err).max() < self.ik_tolerance:
                break
            mujoco.mj_jacSite(m, d, jp, jr, self.site)
            J = np.vstack([jp[:, self.joint_dof], jr[:, self.joint_dof]])
            q = q + J.T @ np.linalg.solve(J @ J.T + self.ik_damping * np.eye(6), err)
            q = np.clip(q, self.joint_range[:, 0], self.joint_range[:, 1])
        self._q = q
        return q

    def _site_pos(self) -> np.ndarray:
        return self.d.site_xpos[self.site].copy()

    def _track(self, target: np.ndarray, rot: np.ndarray) -> None:
        """One control chunk towards the cup pose (``target``, ``rot``)."""
        self.d.ctrl[self.act] = self.ik(target, rot)
        self._step(self.chunk)

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        x, y, z, yaw = pose
        m, d, cup = self.m, self.d, self.cup
        dt = m.opt.timestep * self.chunk
        rot = self.cup_rotation(yaw)
        # Approach: the arm arrives with the cup just clear of the target height and of every box under it.
        clear = max(z + self.approach_clearance, self._tops_under(pose[:2]) + 0.006)
        self._set_q(self.ik(np.array([x, y, clear]), rot, READY_QPOS))
        cup.command(0.0)
        mujoco.mj_forward(m, d)
        contact = False
        for z_cmd in descent(clear, z - self.press_depth, self.descend_speed, dt):
            self._track(np.array([x, y, z_cmd]), rot)
            if cup.touch() > cup.contact_force:
                contact = True
                break
        contact = contact or cup.pads_touching()
        here = self._site_pos()
        cup.command(cup.vacuum_level())
        self._track(here - np.array([0.0, 0.0, 0.002]), rot)  # a light press while the vacuum builds
        start = self._site_pos()
        lift = lift_profile(start[2], start[2] + self.env.criteria.lift_height, self.lift_speed, self.lift_accel, dt)
        for k, z_cmd in enumerate(lift):  # the gantry's profile
            if k % 2 == 0:  # re-check the seal every other chunk: a box that tips unseals and drops
                cup.command(cup.vacuum_level())
            self._track(np.array([start[0], start[1], z_cmd]), rot)
        self._held = (start, rot)
        return contact, self._judged_hold()

    def put_back(self) -> None:
        """Lower back to where the pack was picked, release it and rise clear."""
        start, rot = self._held
        dt = self.m.opt.timestep * self.chunk
        z_cmd, z_goal = self._site_pos()[2], start[2] + 0.001
        while z_cmd > z_goal:
            z_cmd = max(z_goal, z_cmd - self.descend_speed * dt)
            self._track(np.array([start[0], start[1], z_cmd]), rot)
        self._step(2 * self.chunk)  # let the pack come to rest on its place before the vacuum goes
        self.cup.command(0.0)
        self._step(5 * self.chunk)
        self._track(start + np.array([0.0, 0.0, 0.05]), rot)
        self._step(4 * self.chunk)


def _base_beside_table(robot_model: ManipulatorModel, table_z: float, table_length: float) -> tuple[float, ...]:
    """robosuite's own placement of the arm at the table's edge."""
    return robot_model.base_xpos_offset["table"](table_length)


PANDA = RobotSpec(
    name="panda",
    model="Panda",
    executor=PandaExecutor,
    base_xpos=_base_beside_table,
    controller=panda_controller_config,
    fast_reset=True,
    gravity_compensated=(*(f"link{k}" for k in range(1, 8)), "right_hand"),
)
