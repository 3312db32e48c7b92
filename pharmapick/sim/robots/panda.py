"""The Panda arm with the suction gripper, driven through robosuite's OSC controller (the paper's arm setting).

Every motion goes through ``env.step`` with an absolute OSC_POSE goal in the robot base frame, interpolated
here at a bounded Cartesian speed so the operational-space controller never sees a step input. This is slow by
design (robosuite runs the controller in Python at every 2 ms substep); the gantry is the fast default. The
controller keeps internal state, so every episode takes robosuite's full reset.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel
from scipy.spatial.transform import Rotation

from pharmapick.sim.executor import GraspExecutor, PickTask
from pharmapick.sim.robots.spec import RobotSpec
from pharmapick.sim.workspace import Workspace

# Joint 1 turned by +90 degrees from robosuite's home pose: the arm waits beside the table, out of the view.
PARK_QPOS = np.array([np.pi / 2, np.pi / 16.0, 0.0, -np.pi / 2.0 - np.pi / 3.0, 0.0, np.pi - 0.2, np.pi / 4])


def panda_controller_config() -> dict:
    """robosuite's default Panda OSC_POSE, switched to absolute goals in the base frame."""
    cfg = load_composite_controller_config(robot="Panda")
    arm = cfg["body_parts"]["right"]
    arm.update(input_type="absolute", input_ref_frame="base", kp=300, damping_ratio=1.0, interpolation=None)
    return cfg


class PandaExecutor(GraspExecutor):
    """Approach, descend, suction and lift with the Panda through OSC (env.step)."""

    travel_speed = 1.0  # m/s, Cartesian goal interpolation
    descend_speed = 0.2
    lift_speed = 0.25  # gentle, as the gantry: a fast OSC lift shakes off-centre boxes loose
    clearance = 0.04  # pre-grasp height above the requested pose (m)
    reach = 0.85  # comfortable reach from the shoulder (m)
    shoulder_height = 0.333  # shoulder joint above the base (m)
    # The OSC arm sways after the lift: its load cell reads within 0.5 g after ~0.35 s (measured on 60 g and 110 g
    # packs, 3 lifts each; the gantry's servos settle in 0.16 s).
    weigh_settle_s = 0.4
    weigh_window_s = 0.1

    def __init__(self, env: PickTask, workspace: Workspace):
        super().__init__(env, workspace)
        robot = env.robots[0]
        self.robot = robot
        m = self.m
        self.joint_qpos = [
            m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in robot.robot_joints
        ]
        self.joint_dof = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in robot.robot_joints]
        base = robot.robot_model.naming_prefix + "base"
        self.base_pos = env.sim.data.get_body_xpos(base).copy()
        self.base_rot = env.sim.data.get_body_xmat(base).copy()
        self.site = robot.eef_site_id["right"]
        self.dt = env.control_timestep

    def park(self) -> None:
        """Beside the table (joint 1 at +90 degrees), suction off, controller goal reset to that pose."""
        d = self.d
        for k, a in enumerate(self.joint_qpos):
            d.qpos[a] = PARK_QPOS[k]
            d.qvel[self.joint_dof[k]] = 0.0
        self.cup.command(0.0)
        mujoco.mj_forward(self.m, d)
        controller = self.robot.composite_controller.part_controllers["right"]
        controller.update(force=True)
        controller.reset_goal()

    def in_workspace(self, pose: np.ndarray) -> bool:
        """Over the table (see :class:`~pharmapick.sim.workspace.Workspace`) and within the arm's reach."""
        x, y, z = pose[:3]
        shoulder = self.base_pos + np.array([0.0, 0.0, self.shoulder_height])
        reach = np.linalg.norm(np.array([x, y, z + 0.1]) - shoulder)
        return bool(self.workspace.contains(self.env.table, pose) and reach < self.reach)

    # ------------------------------------------------------------------------------------------- motion
    def _eef(self) -> np.ndarray:
        return self.d.site_xpos[self.site].copy()

    def _goal_rotvec(self, yaw: float) -> np.ndarray:
        # Cup axis (site +z) pointing straight down, rotated about the world z axis by the requested yaw.
        yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
        r_world = Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)
        r_base = Rotation.from_matrix(self.base_rot.T) * r_world
        return r_base.as_rotvec()

    def _send(self, target: np.ndarray, rotvec: np.ndarray, suction: float) -> None:
        goal = self.base_rot.T @ (target - self.base_pos)
        if suction > 0:  # the gripper action maps [-1, 1] onto the vacuum level [0, 1]
            suction = 2 * self.cup.vacuum_level() - 1
        self.env.step(np.concatenate([goal, rotvec, [suction]]))
        self.check_stable()

    def _move(self, target: np.ndarray, rotvec: np.ndarray, speed: float, suction: float, stop_on_contact=False):
        start = self._eef()
        dist = np.linalg.norm(target - start)
        n = max(1, int(np.ceil(dist / (speed * self.dt))))
        for k in range(1, n + 1):
            self._send(start + (target - start) * k / n, rotvec, suction)
            if stop_on_contact and self.cup.touch() > self.cup.contact_force:
                return True
        return False

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        x, y, z, yaw = pose
        cup = self.cup
        rot = self._goal_rotvec(yaw)
        pre = np.array([x, y, z + self.clearance])
        self._move(pre, rot, self.travel_speed, -1.0)
        for _ in range(12):  # settle at the pre-grasp pose until the cup is within 3 mm of it
            self._send(pre, rot, -1.0)
            if np.linalg.norm(self._eef() - pre) < 0.003:
                break
        # The controller tracks the grasp site; the pads' face is where contact happens.
        bottom = np.array([x, y, z - self.press_depth])
        contact = self._move(bottom, rot, self.descend_speed, -1.0, True)
        for _ in range(8):  # the OSC lags its goal: wait for the cup to arrive (or touch)
            if contact or self._eef()[2] < bottom[2] + 0.002:
                break
            self._send(bottom, rot, -1.0)
            contact = cup.touch() > cup.contact_force
        contact = contact or cup.pads_touching()
        here = self._eef()
        for _ in range(2):
            self._send(here - np.array([0, 0, 0.002]), rot, 1.0)
        lift = here + np.array([0.0, 0.0, self.env.criteria.lift_height + 0.01])
        self._move(lift, rot, self.lift_speed, 1.0)
        self._held = (here, lift, rot)  # where the pack was picked and where it is held (put_back, _hold_step)
        forces = []
        for _ in range(5):
            self._send(lift, rot, 1.0)
            forces.append(cup.load())
        return contact, float(np.mean(forces[len(forces) // 2 :]))

    def _hold_step(self) -> float:
        """One control step at the held pose, suction on."""
        _, lift, rot = self._held
        self._send(lift, rot, 1.0)
        return self.dt

    def put_back(self) -> None:
        """Lower back to where the pack was picked, release it and rise clear."""
        here, _, rot = self._held
        place = here + np.array([0.0, 0.0, 0.001])
        self._move(place, rot, self.descend_speed, 1.0)
        for _ in range(3):
            self._send(place, rot, -1.0)
        self._move(place + np.array([0.0, 0.0, 0.05]), rot, self.lift_speed, -1.0)


def _base_beside_table(robot_model: ManipulatorModel, table_z: float, table_length: float) -> tuple[float, ...]:
    """robosuite's own placement of the arm at the table's edge."""
    return robot_model.base_xpos_offset["table"](table_length)


PANDA = RobotSpec(
    name="panda",
    model="Panda",
    executor=PandaExecutor,
    base_xpos=_base_beside_table,
    controller=panda_controller_config,
)
