"""Grasp executors: turn a world grasp pose (x, y, z, yaw) into one physical suction-pick attempt.

An attempt approaches above the pose at a safe travel height, descends until the cup touches something (or the
target depth plus a small press is reached), switches suction on (through the seal model of
:mod:`~pharmapick.sim.suction`), lifts by ``criteria.lift_height`` and holds; :func:`~pharmapick.sim.outcomes.judge`
then classifies it. With ``criteria.interlock`` on, a lifted pack is then weighed and, where weight cannot tell,
its code read (:mod:`~pharmapick.sim.interlock`); a mismatch puts it back. :class:`GraspExecutor` holds what every
robot shares (input and workspace checks, the physics watchdog, the interlock, the bookkeeping); each robot's motion
lives in its own module under :mod:`pharmapick.sim.robots`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol

import mujoco
import numpy as np

from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.placement import ScenePlacement
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.cell.stock import Stock
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.interlock import verify
from pharmapick.sim.outcomes import GraspOutcome, judge
from pharmapick.sim.scenes import SceneConfig
from pharmapick.sim.state import PickState, TableGeometry, read_box_poses
from pharmapick.sim.suction import SuctionCup
from pharmapick.sim.workspace import Workspace


class PickTask(Protocol):
    """The task as the executors and robots drive it (:class:`pharmapick.sim.task.PharmacyPick` is one): its
    simulation, the pick's state, the cell's parts and the robosuite step. Declared here so that dependencies run
    one way, task -> robots -> executor -> the cell's parts."""

    sim: Any
    robots: list
    control_timestep: float
    codes: bool
    """Packs carry printed GS1 codes: the interlock scans each lifted one (:meth:`Stock.scan_held`)."""
    cell_model: CellModel
    seeds: EpisodeSeeds
    placement: ScenePlacement
    stock: Stock
    scene: SceneConfig

    @property
    def mj_model(self) -> mujoco.MjModel: ...

    @property
    def mj_data(self) -> mujoco.MjData: ...

    @property
    def pick(self) -> PickState: ...

    @property
    def criteria(self) -> GraspCriteria: ...

    @property
    def table(self) -> TableGeometry: ...

    @property
    def table_z(self) -> float: ...

    @property
    def box_body(self) -> np.ndarray: ...

    def step(self, action: np.ndarray) -> Any: ...

    def recover_physics(self) -> None: ...

    def physics_warnings(self) -> int: ...


def descent(z_start: float, z_goal: float, speed: float, dt: float) -> Iterator[float]:
    """The cup's commanded height at each control chunk of a descent from ``z_start`` to ``z_goal`` at ``speed``
    (a few chunks more at the goal, for the servo to arrive): the caller stops at contact."""
    z = z_start
    for _ in range(int((z_start - z_goal) / (speed * dt)) + 6):
        z = max(z_goal, z - speed * dt)
        yield z


def lift_profile(z0: float, top: float, speed: float, accel: float, dt: float) -> Iterator[float]:
    """The cup's commanded height at each control chunk of a lift from ``z0`` to ``top``: a trapezoidal velocity
    profile (accelerate, cruise at ``speed``, decelerate), since a jerk-free lift does not tear the box off."""
    z, v = z0, 0.0
    while z < top:
        v = min(speed, v + accel * dt, np.sqrt(2 * accel * (top - z)) + 1e-3)
        z = min(top, z + v * dt)
        yield z


class PhysicsUnstable(Exception):
    """The simulation blew up during an attempt (non-finite accelerations, MuJoCo warnings, runaway speeds)."""


class GraspExecutor:
    """One suction-pick attempt of a robot; subclasses implement :meth:`park`, :meth:`_attempt` and the reach."""

    press_depth = 0.006  # how far below the requested contact height the cup is pushed (m)
    chunk = 10  # physics steps between control updates
    hold_chunks = 3  # control chunks held after the lift, the load cell read (the outcome's force)
    max_speed = 500.0  # any joint speed above this is a blow-up (rad/s or m/s)
    # The load cell settles within ~0.15 s of the lift (an exponential approach, 0.1 g left after 0.16 s,
    # measured on every catalogue drug); it is then read over a short window.
    weigh_settle_s = 0.16
    weigh_window_s = 0.08

    def __init__(self, env: PickTask, workspace: Workspace):
        self.env = env
        self.m, self.d = env.mj_model, env.mj_data
        self.cup = SuctionCup(self.m, self.d, env.robots[0].gripper["right"])
        self.workspace = workspace

    def park(self) -> None:
        """Put the robot where the overhead camera does not see it, suction off."""
        raise NotImplementedError

    def in_workspace(self, pose: np.ndarray) -> bool:
        """True when the pose lies in the table workspace and within the robot's reach."""
        raise NotImplementedError

    def _attempt(self, pose: np.ndarray) -> tuple[bool, float]:
        """Approach, descend, suction on, lift, hold; returns (cup touched something, force after the lift)."""
        raise NotImplementedError

    def _step(self, n: int) -> None:
        """``n`` physics steps at the commanded controls, then the physics watchdog."""
        mujoco.mj_step(self.m, self.d, nstep=n)
        self.check_stable()

    def _hold_step(self) -> float:
        """Hold the commanded pose, suction on, for one control chunk; returns its length (s)."""
        self._step(self.chunk)
        return self.chunk * self.m.opt.timestep

    def _judged_hold(self) -> float:
        """After the lift: hold ``hold_chunks`` chunks reading the load cell, renew the suction; the force the
        outcome is judged on (the mean of the later half of the readings)."""
        forces = []
        for _ in range(self.hold_chunks):
            self._step(self.chunk)
            forces.append(self.cup.load())
        self.cup.command(self.cup.vacuum_level())
        return float(np.mean(forces[len(forces) // 2 :]))

    def put_back(self) -> None:
        """Lower what the cup holds back to where it was picked, release it and move clear."""
        raise NotImplementedError

    def weigh(self) -> float:
        """Hold still until the load cell settles, then the held weight (N) averaged over the reading window."""
        held, readings = 0.0, []
        gain = self.env.placement.suction_gain()  # the cup's pull as its vacuum sensor reads it (this pick's seal)
        while held < self.weigh_settle_s + self.weigh_window_s:
            held += self._hold_step()
            if held > self.weigh_settle_s:
                readings.append(self.cup.held_weight(gain))
        return float(np.mean(readings))

    def execute(self, pose: np.ndarray) -> GraspOutcome:
        """One grasp attempt at world pose (x, y, z, yaw)."""
        if pose.shape != (4,) or not np.isfinite(pose).all():
            return GraspOutcome(False, "invalid_action", pose=np.asarray(pose).tolist())
        if not self.in_workspace(pose):
            return GraspOutcome(False, "out_of_workspace", pose=pose.tolist())
        t0 = self.d.time
        self.cup.start_attempt()
        radius = self.env.scene.contact_radius
        held = self.env.cell_model.hold_far(pose[:2], radius) if radius > 0 else []
        try:
            out = self._execute(pose)
        finally:
            if held:
                self.env.cell_model.release_held(held)
        out.pose = pose.tolist()
        out.sim_time = float(self.d.time - t0)
        return out

    def _execute(self, pose: np.ndarray) -> GraspOutcome:
        try:
            contact, force = self._attempt(pose)
        except PhysicsUnstable:
            self.env.recover_physics()
            return GraspOutcome(False, "unstable_physics")
        out = self._judge(contact, force)
        if self.env.criteria.interlock and out.reason in ("success", "wrong_drug"):
            try:
                self._interlock(out)
            except PhysicsUnstable:
                self.env.recover_physics()
                return GraspOutcome(False, "unstable_physics")
        return out

    def _judge(self, contact: bool, force: float) -> GraspOutcome:
        """:func:`~pharmapick.sim.outcomes.judge` on the boxes' poses now and what the cup sensed."""
        pick, cup = self.env.pick, self.cup
        boxes = set(pick.box_body.tolist())
        cup_on_box = cup.touched_body in boxes or cup.touches_any(boxes)
        _, sealed = cup.seal()
        carried = ~self.env.cell_model.grounded(sealed)
        return judge(pick, read_box_poses(self.d, pick.box_body), contact, force, cup_on_box, carried)

    def _interlock(self, out: GraspOutcome) -> None:
        """Weigh (and where needed scan) the lifted pack; a mismatch puts it back and fails the attempt."""
        weight = self.weigh()
        pick = self.env.pick
        _, sealed_body = self.cup.seal()
        poses = read_box_poses(self.d, pick.box_body)
        scan = self.env.stock.scan_held if self.env.codes else None
        reading = verify(pick, weight, sealed_body, poses, self.env.seeds.episode_generator("interlock"), scan)
        out.held_mass_g, out.interlock = reading.mass_g, reading.verdict
        double = reading.accepted and self.carried_besides(sealed_body)
        if reading.accepted and out.mispick and not double:
            # the wrong pack that came up with the held one fell back while it was weighed: the held pack, of the
            # requested drug as the scan read it, leaves alone; judged again on what the cup holds now
            again = self._judge(out.contact, out.force)
            if not again.mispick:
                out.success, out.reason, out.mispick = again.success, again.reason, False
                out.lifted_slot, out.lift_height, out.tilt_deg = again.lifted_slot, again.lift_height, again.tilt_deg
        if double:
            out.interlock = "double_pick"  # two packs would leave for one: both go back
            if reading.scanned and self.env.codes:
                pick.dispensed.discard(
                    self.env.stock.pack_code(int(np.flatnonzero(pick.box_body == sealed_body)[0])).serial
                )
            self.put_back()
            out.success = False
            out.reason = "mispick_caught" if out.mispick else "interlock_rejected"
            return
        if not reading.accepted:
            self.put_back()
            out.success = False
            if out.mispick:
                out.reason = "mispick_caught"
            else:
                out.reason = "expired_rejected" if reading.verdict == "expired" else "interlock_rejected"

    def carried_besides(self, sealed_body: int) -> bool:
        """Whether a pack other than the sealed one came up with it: raised >= ``min_lift`` and resting on nothing that
        stands (riding on the held pack: :meth:`CellModel.grounded <pharmapick.sim.cell.model.CellModel.grounded>`)."""
        pick = self.env.pick
        rise = self.d.xpos[pick.box_body][:, 2] - pick.rest_pos[:, 2]
        up = (rise >= pick.criteria.min_lift) & ~self.env.cell_model.grounded(sealed_body) & pick.present
        return bool((up & (pick.box_body != sealed_body)).any())

    def _tops_under(self, xy: np.ndarray) -> float:
        """Highest box top within the cup's reach of `xy` (the table if none)."""
        env = self.env
        tops = env.cell_model.box_tops()
        pos = self.d.xpos[env.box_body][:, :2]
        radius = np.linalg.norm(env.pick.slot_size[:, :2], axis=1) / 2 + 0.02
        near = np.linalg.norm(pos - xy, axis=1) < radius
        return float(tops[near].max()) if near.any() else env.table_z

    def check_stable(self) -> None:
        """Raise :class:`PhysicsUnstable` when the last physics step went wrong."""
        d = self.d
        if not np.isfinite(d.qacc).all() or self.env.physics_warnings() > 0:
            raise PhysicsUnstable
        if np.abs(d.qvel).max() > self.max_speed:
            raise PhysicsUnstable

    def release(self, steps: int = 100) -> None:
        """Switch the suction off and let physics run (a held box drops)."""
        self.cup.command(0.0)
        mujoco.mj_step(self.m, self.d, nstep=steps)
