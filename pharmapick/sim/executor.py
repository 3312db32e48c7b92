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

import copy
from collections.abc import Iterator
from typing import Any, Protocol

import mujoco
import numpy as np

from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.placement import ScenePlacement
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.cell.stock import Stock
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.faults import (
    FOLLOWING_CHUNKS,
    FOLLOWING_ERROR,
    STOPPED_EFFORT,
    TARE_DEADBAND_G,
    VACUUM_FLOOR,
    FaultLog,
)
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
    cell_config: CellConfig
    """The cell's options (its ``faults``: whether faults are modelled, and so whether the cell's monitors run)."""
    cell_model: CellModel
    faults: FaultLog
    """This attempt's faults (:mod:`pharmapick.sim.faults`): what is drawn, what bit, what the cell noticed."""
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


class CellFault(Exception):
    """The cell's own sensors saw a fault mid-attempt (its reason: ``vacuum_lost``, ``robot_stopped``)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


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
    # The tare before each attempt reads the parked, empty cup once it has held still this long (the park's servo
    # settles within ~0.1 s: the reading is then within 0.01 g of zero, measured on the gantry).
    tare_settle_s = 0.2

    def __init__(self, env: PickTask, workspace: Workspace):
        self.env = env
        self.m, self.d = env.mj_model, env.mj_data
        self.cup = SuctionCup(self.m, self.d, env.robots[0].gripper["right"])
        self.workspace = workspace
        self._servos = np.zeros(0, dtype=int)
        """The robot's position servos (actuators): the following-error watchdog reads their joints' encoders."""
        self._servo_qpos = np.zeros(0, dtype=int)
        self._t0 = 0.0
        self._suction_on_at: float | None = None
        self._stopped_at: np.ndarray | None = None  # the servos' held targets once the drives stopped
        self._last_intent: np.ndarray | None = None  # the servos' commands at the last chunk
        self._lagging = 0
        self._armed = False  # an attempt runs: its faults apply and the cell's watchdogs watch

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
        """``n`` physics steps at the commanded controls, then the physics watchdog and the cell's own: the vacuum
        sensor and the drives' following error (a :class:`CellFault`)."""
        faults = self.env.faults.draw
        if self._armed and (faults.vacuum_after_s is not None or faults.stop_after_s is not None):
            self._fault_step(n)
        else:
            mujoco.mj_step(self.m, self.d, nstep=n)
        self.check_stable()
        if self._armed:
            self._watch()

    def _fault_step(self, n: int) -> None:
        """``n`` physics steps with this attempt's vacuum and drive faults applied where their time has come."""
        d, cup, log = self.d, self.cup, self.env.faults
        draw = log.draw
        if cup.commanded > 0 and self._suction_on_at is None:
            self._suction_on_at = float(d.time)
        if draw.vacuum_after_s is not None and self._suction_on_at is not None:
            t = d.time - self._suction_on_at - draw.vacuum_after_s
            if t >= 0:
                cup.supply = max(0.0, 1.0 - t / draw.vacuum_decay_s) if draw.vacuum_decay_s > 0 else 0.0
                cup.command(cup.commanded)
                log.injected.add("vacuum_lost")
        intent = d.ctrl[self._servos].copy()
        moving = self._last_intent is not None and not np.array_equal(intent, self._last_intent)
        self._last_intent = intent
        if draw.stop_after_s is not None and self._stopped_at is None and moving and self._servos.size:
            if d.time - self._t0 >= draw.stop_after_s:
                self._stopped_at = d.qpos[self._servo_qpos].copy()  # the drives stop and hold where they are
                log.injected.add("robot_stopped")
        if self._stopped_at is None:
            mujoco.mj_step(self.m, self.d, nstep=n)
            return
        d.ctrl[self._servos] = self._stopped_at
        mujoco.mj_step(self.m, self.d, nstep=n)
        d.ctrl[self._servos] = intent  # what the cell commands (its watchdog compares the encoders with it)

    def _watch(self) -> None:
        """The cell's watchdogs, on its own sensors: a line vacuum below :data:`VACUUM_FLOOR` with the valve open
        (``vacuum_lost``); joints :data:`FOLLOWING_ERROR` from their commands for :data:`FOLLOWING_CHUNKS` chunks
        running (``robot_stopped``)."""
        cup = self.cup
        if cup.commanded > 0 and cup.line_vacuum() < VACUUM_FLOOR:
            raise CellFault("vacuum_lost")
        if self._servos.size:
            self._lagging = self._lagging + 1 if self._drive_idle_behind() else 0
            if self._lagging >= FOLLOWING_CHUNKS:
                raise CellFault("robot_stopped")

    def _drive_idle_behind(self) -> bool:
        """A joint :data:`FOLLOWING_ERROR` behind its command while its drive's effort (the actuator force, a drive's
        motor current) is under :data:`STOPPED_EFFORT` of what a running servo exerts at that error: the drive
        stopped. A blocked robot (the cup sealed on the tote's floor, pressed on a rim) lags as far but pushes: not a
        stop."""
        m, d, servos = self.m, self.d, self._servos
        err = d.ctrl[servos] - d.qpos[self._servo_qpos]
        k = int(np.argmax(np.abs(err)))
        if abs(err[k]) <= FOLLOWING_ERROR:
            return False
        a = servos[k]
        expected = abs(m.actuator_gainprm[a, 0] * err[k])
        if m.actuator_forcelimited[a]:
            expected = min(expected, float(np.abs(m.actuator_forcerange[a]).max()))
        return abs(float(d.actuator_force[a])) < STOPPED_EFFORT * expected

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

    can_carry = False
    """The robot can carry a held pack across the tote (:meth:`_carry`): the cell may move packs aside."""

    def _carry(self, place: np.ndarray, slot: int) -> None:
        """Carry the held pack ``slot`` clear of every other pack to ``place`` (x, y, yaw of the pack on the floor)
        and set it down there, the suction still on."""
        raise NotImplementedError

    def relocate(self, grasp: np.ndarray, place: np.ndarray) -> GraspOutcome:
        """The cell's own move of a pack aside (:mod:`~pharmapick.sim.cell.clearing`): lift the pack under ``grasp``
        (x, y, z, yaw), carry it to ``place`` (x, y, yaw on the tote's floor), let go. Nothing is dispensed or
        judged; the outcome's reason is ``moved_aside`` and its ``lifted_slot`` the pack carried (-1: the cup came
        away with nothing). The attempt's faults do not apply to it (they are drawn for the pick)."""
        t0 = self.d.time
        self.cup.start_attempt()
        radius = self.env.scene.contact_radius
        held = self.env.cell_model.hold_far(grasp[:2], radius) if radius > 0 else []
        slot, reason = -1, "moved_aside"
        try:
            self._attempt(grasp)
            _, sealed = self.cup.seal()
            hit = np.flatnonzero(self.env.pick.box_body == sealed)
            if hit.size:
                slot = int(hit[0])
                self._carry(place, slot)
            self.release()
            self.check_stable()
        except PhysicsUnstable:
            self.env.recover_physics()
            slot, reason = -1, "unstable_physics"
        finally:
            if held:
                self.env.cell_model.release_held(held)
        return GraspOutcome(False, reason, lifted_slot=slot, pose=grasp.tolist(), sim_time=float(self.d.time - t0))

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
        monitored = self.env.cell_config.faults.active  # faults modelled: the cell's monitors run (none: as before)
        if monitored:
            self._start_faults()
        radius = self.env.scene.contact_radius
        held = self.env.cell_model.hold_far(pose[:2], radius) if radius > 0 else []
        self._armed = monitored
        try:
            out = self._execute(pose)
        finally:
            self._armed, self._stopped_at, self.cup.supply = False, None, 1.0
            if held:
                self.env.cell_model.release_held(held)
        out.pose = pose.tolist()
        out.sim_time = float(self.d.time - t0)
        return out

    def _start_faults(self) -> None:
        """Arm this attempt's faults, and tare the load cell (the cup empty and still: the robot parked)."""
        cup, log = self.cup, self.env.faults
        cup.supply, self._suction_on_at, self._stopped_at, self._lagging = 1.0, None, None, 0
        self._last_intent = None
        self._t0 = float(self.d.time)
        self._find_servos()
        cup.drift_n = log.draw.drift_g / 1000.0 * self.env.pick.gravity
        if log.draw.drift_g:
            log.injected.add("load_cell_drift")
        cup.zero_n = 0.0
        empty = cup.held_weight(self.env.placement.suction_gain(), self._still_parked())
        if abs(empty) / self.env.pick.gravity * 1000.0 > TARE_DEADBAND_G:
            cup.zero_n = empty
            log.detected.add("load_cell_drift")

    def _find_servos(self) -> None:
        """The robot's position servos now (a robot may set its gains after the executor is made)."""
        m = self.m
        servos = [
            a
            for a in range(m.nu)
            if a != self.cup.actuator
            and m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
            and m.actuator_biasprm[a, 1] < 0
        ]
        self._servos = np.array(servos, dtype=int)
        self._servo_qpos = np.array([m.jnt_qposadr[m.actuator_trnid[a, 0]] for a in servos], dtype=int)

    def _still_parked(self) -> mujoco.MjData:
        """The cell as it is once the parked robot has held still for :attr:`tare_settle_s` (a tare waits for a
        steady reading), stepped on a copy: the live episode goes on from where it is, as without a tare."""
        scratch = copy.copy(self.d)
        mujoco.mj_step(self.m, scratch, nstep=max(1, int(round(self.tare_settle_s / self.m.opt.timestep))))
        return scratch

    def _execute(self, pose: np.ndarray) -> GraspOutcome:
        try:
            contact, force = self._attempt(pose)
        except PhysicsUnstable:
            self.env.recover_physics()
            return GraspOutcome(False, "unstable_physics")
        except CellFault as fault:
            return self._faulted(fault.reason)
        out = self._judge(contact, force)
        if self.env.criteria.interlock and out.reason in ("success", "wrong_drug"):
            dispensed = set(self.env.pick.dispensed)
            try:
                self._interlock(out)
            except PhysicsUnstable:
                self.env.recover_physics()
                return GraspOutcome(False, "unstable_physics")
            except CellFault as fault:
                self.env.pick.dispensed.intersection_update(dispensed)  # nothing left the cell
                return self._faulted(fault.reason, out)
            if not out.success and out.reason != "wrong_drug":
                # the scan passed the pack but the attempt failed after it (judged again once weighed: a tilt, a
                # drop): it stays in the cell, and its serial with it (else the next pick of it reads as reused)
                self.env.pick.dispensed.intersection_update(dispensed)
        return out

    def _faulted(self, reason: str, judged: GraspOutcome | None = None) -> GraspOutcome:
        """The attempt a fault ended: nothing dispensed, the suction off (a held pack falls back); the drives'
        stop, if any, is cleared (the cell's recovery) so the run goes on."""
        log = self.env.faults
        log.detected.add(reason)
        log.failed = reason
        self._stopped_at = None
        self.cup.supply = 1.0
        try:
            self.release()
            self.check_stable()
        except PhysicsUnstable:
            self.env.recover_physics()
        out = GraspOutcome(False, reason)
        if judged is not None:
            out.lifted_slot, out.contact, out.force = judged.lifted_slot, judged.contact, judged.force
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
