"""Suction sensing and the seal model: what the cup touches, what its load cell reads, how much vacuum it holds.

MuJoCo's adhesion actuator pulls with full force through any single contact, but a real cup whose lip hangs
over a rim or an edge leaks and holds almost nothing: :meth:`SuctionCup.vacuum_level` scales the suction by the
seal (full vacuum only while every pad seals on one box face). Every robot's executor goes through it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from pharmapick.sim.cup import SEAL_GAP_M, SEAL_NORMAL

if TYPE_CHECKING:
    from robosuite.models.grippers import GripperModel


class SuctionCup:
    """The suction gripper of a robot: its sensors, its actuator and the seal model, on the task's MuJoCo model/data."""

    contact_force = 0.5  # touch reading that counts as contact during the descent (N)
    leak_level = 0.1  # vacuum left when the lip does not seal (fraction of full suction)
    seal_gap = SEAL_GAP_M  # a pad seals when it is this close to a face ...
    seal_normal = SEAL_NORMAL  # ... whose normal is within ~25.8 degrees of the cup axis

    def __init__(self, m: mujoco.MjModel, d: mujoco.MjData, gripper: GripperModel):
        """``gripper``: the robosuite model of the suction gripper (its actuator, sensor, pad geom and body names)."""
        self.m, self.d = m, d
        names = [m.actuator(i).name for i in range(m.nu)]
        self.actuator = names.index(gripper.actuators[0])
        touch = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.sensors[2])
        self.touch_adr = m.sensor_adr[touch]
        force = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, gripper.sensors[0])
        self.force_adr = m.sensor_adr[force]
        # The wrist load cell carries the gripper's own weight: tare it off so it reads the held load.
        cup_root = m.body(gripper.root_body).id
        self.mount_body = cup_root
        """The gripper's root, where the wrist load cell sits (its z axis is the cell's; a bellows head tilts below)."""
        self.tare = float(m.body_subtreemass[cup_root] * np.linalg.norm(m.opt.gravity))
        self.pad_geoms = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p) for p in gripper.important_geoms["pads"]}
        self.cup_body = m.body(gripper.naming_prefix + "cup").id
        self._is_pad = np.zeros(m.ngeom, dtype=bool)
        self._is_pad[list(self.pad_geoms)] = True
        # How far the outer pads sit from the cup's axis: all five seal only where the face reaches this far.
        self.pad_span = float(max(np.linalg.norm(m.geom_pos[g][:2]) for g in self.pad_geoms))
        self.touched_body = -1  # first body the cup sealed on during the current attempt
        self.supply = 1.0
        """The share of the commanded vacuum the supply delivers (1: healthy; a vacuum fault lowers it)."""
        self.commanded = 0.0
        """The suction level the cell last commanded (its valve: > 0 open)."""
        self.drift_n = 0.0
        """The wrist load cell's zero offset (N; a drift fault's), in every weight reading."""
        self.zero_n = 0.0
        """The offset the cell's last tare found and takes off every weight reading (N)."""
        if -1 in self.pad_geoms:
            raise RuntimeError(f"suction pad geoms not found: {gripper.important_geoms['pads']}")

    def start_attempt(self) -> None:
        """Forget what the previous attempt touched."""
        self.touched_body = -1

    def touch(self) -> float:
        """The cup's touch sensor (N)."""
        return float(self.d.sensordata[self.touch_adr])

    def load(self) -> float:
        """Normal force along the cup axis read by the wrist load cell, minus the gripper's weight (N)."""
        fz = float(self.d.sensordata[self.force_adr + 2])
        return abs(fz) - self.tare

    def held_weight(self, gain: float, data: mujoco.MjData | None = None) -> float:
        """Weight of what the cup holds (N), as a tared wrist load cell reads it (0 when it holds nothing).

        MuJoCo applies an adhesion actuator's pull outside the body forces its force sensor sums (``cfrc_int``), so
        the sensor reads the pads' contact reaction (vacuum pull minus the held weight, less the gripper's weight)
        instead of the held weight. The pull is known: ``gain`` x the commanded level (what a real cup's pressure
        sensor gives), which MuJoCo shares equally among the pads' contacts along each contact normal; its component
        along the cup axis is added back, giving what a load cell at the wrist would read. (Without the normals a
        pack hanging with one pad on its rim reads ~15 g heavy: that pad's normal leans ~20 degrees.)
        """
        d = self.d if data is None else data
        fz = float(d.sensordata[self.force_adr + 2])
        return self._axial_pull(gain, d) - fz - self.tare + self.drift_n - self.zero_n

    def _axial_pull(self, gain: float, d: mujoco.MjData) -> float:
        """The adhesion's pull along the load cell's axis (N): ``gain`` x level split over the pads' contacts, each
        along its normal (0 without a contact: adhesion acts through contacts only). The cell's axis, not the cup's:
        a bellows head (``criteria.bellows_deg``) hangs tilted under an off-centre pack, and its pull's component
        along the cell is what the cell misses (taken along the tilted cup, 23 of 80 grasps 12 mm off the face's
        centre were weighed wrong and put back; along the cell, none)."""
        if d.ncon == 0:
            return 0.0
        con = d.contact
        mine = self._is_pad[con.geom1] | self._is_pad[con.geom2]
        if not mine.any():
            return 0.0
        axis = d.xmat[self.mount_body].reshape(3, 3)[:, 2]
        along = np.abs(con.frame[mine, :3] @ axis)
        return gain * float(d.ctrl[self.actuator]) * float(along.mean())

    def pads_touching(self) -> bool:
        """True when any pad is within 1 mm of (or in) contact with something."""
        d = self.d
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1 in self.pad_geoms or c.geom2 in self.pad_geoms) and c.dist < 0.001:
                return True
        return False

    def touches_any(self, bodies: set[int]) -> bool:
        """True when a pad has a contact with any of `bodies` (body ids)."""
        d, m = self.d, self.m
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 in self.pad_geoms or c.geom2 in self.pad_geoms:
                other = c.geom2 if c.geom1 in self.pad_geoms else c.geom1
                if m.geom_bodyid[other] in bodies:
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

    def vacuum_level(self) -> float:
        """The seal model: the suction (fraction of full vacuum) the cup holds right now with suction on.

        Full vacuum only while every pad seals on one face, ``leak_level`` otherwise; also remembers the first
        body the cup sealed on during the attempt (:attr:`touched_body`).
        """
        n, body = self.seal()
        if body >= 0 and self.touched_body < 0:
            self.touched_body = body
        return 1.0 if n == len(self.pad_geoms) else self.leak_level

    def command(self, level: float) -> None:
        """Command the suction (0 = off, 1 = full vacuum): the actuator gets what the supply delivers of it."""
        self.commanded = level
        self.d.ctrl[self.actuator] = level * self.supply if self.supply != 1.0 else level

    def line_vacuum(self) -> float:
        """The vacuum sensor's reading: the vacuum in the cup's line (fraction of full), what the actuator pulls."""
        return float(self.d.ctrl[self.actuator])
