"""What a grasp attempt did: the outcome vocabulary (:data:`REASONS`), :class:`GraspCriteria`, :class:`GraspOutcome`
and :func:`judge`.

Success needs the requested drug lifted >= ``criteria.min_lift``, hanging within ``max_tilt_deg`` and the cup's
normal-force sensor above ``min_force`` (force alone misleads: a box hanging by one edge can read a large
force), and, with ``criteria.interlock`` on, the mis-pick interlock's confirmation (:mod:`pharmapick.sim.interlock`).
Lifting a pack of any other drug is a mis-pick: ``wrong_drug`` when it is dispensed (no interlock, or the interlock
let it through), ``mispick_caught`` when the interlock caught it and put it back. Any pack of the requested drug
counts as the requested one (a dispensing error is the wrong drug, not another pack of the right one).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from pharmapick.validation import Violation, require_valid, setting

if TYPE_CHECKING:
    from pharmapick.sim.suction import SuctionCup
    from pharmapick.sim.task import PharmacyPick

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
    "mispick_caught",
    "interlock_rejected",
    "target_occluded",
)
"""Outcome reasons, in code order (new ones are appended: a code keeps its meaning in older logs).

``wrong_drug``: a pack of another drug was lifted and dispensed; ``mispick_caught``: it was lifted, the interlock
caught it and put it back (a near-miss); ``interlock_rejected``: the requested drug was lifted but the interlock did
not confirm it (a neighbour dragged along that rose less than ``min_lift``, or a false alarm; put back);
``target_occluded``: no pack of the requested drug shows a spot of its top face where the cup fits, so nothing was
attempted; ``perception_failed``: perception found no candidate for it."""
MISPICK_REASONS = ("wrong_drug", "mispick_caught")
"""The reasons of an attempt that lifted a wrong pack (``GraspOutcome.mispick``): dispensed, caught."""
REASON_CODE = {r: i for i, r in enumerate(REASONS)}
LIFT_MARGIN_M = 0.02
"""The executor lifts at least this much higher than ``min_lift`` (m), so a held box clears the threshold."""


@dataclass
class GraspCriteria:
    """When a grasp attempt counts as a success (all three must hold)."""

    min_lift: float = setting(0.05, gt=0)
    """The requested box must rise at least this much (m)."""
    max_tilt_deg: float = setting(20.0, gt=0, lt=90)
    """... and hang within this tilt from its resting attitude (degrees)."""
    min_force: float = setting(1.0, ge=0)
    """... and the cup's normal (seal) force after the lift must be at least this (N). MuJoCo's adhesion acts
    through the contacts, so the wrist load cell reads the pads' contact normal force, ~(suction_gain - weight)
    while a box is held flat and ~0 once it drops or hangs on a single edge contact."""
    lift_height: float = setting(0.10, ge=0.10)
    """How far the executor lifts after suction (m); at least 10 cm and min_lift + :data:`LIFT_MARGIN_M`."""
    suction_gain: float = setting(10.0, gt=0)
    """Holding force of the suction cup at full vacuum (N); a box heavier than ~gain/g cannot be lifted."""
    interlock: bool = True
    """The mis-pick interlock: weigh the lifted pack (and read its code where weight cannot tell) before it counts
    as dispensed; a mismatch puts it back (``python train.py env.criteria.interlock=false`` turns it off)."""
    load_cell_noise_g: float = setting(1.0, ge=0)
    """Interlock: standard deviation of the wrist load cell's weight reading once settled (grams)."""
    mass_tolerance_g: float = setting(4.0, gt=0)
    """Interlock: the weighed mass must be within this of the requested drug's catalogue mass (grams)."""
    scan_max_tilt_deg: float = setting(30.0, gt=0, le=90)
    """Interlock: the pack's code reads only while its labelled top face is within this of level (degrees)."""

    def constraints(self) -> Iterator[Violation]:
        """The executor lifts higher than success needs, by at least :data:`LIFT_MARGIN_M`."""
        if self.lift_height < self.min_lift + LIFT_MARGIN_M:
            need = self.min_lift + LIFT_MARGIN_M
            yield Violation("lift_height", self.lift_height, f"must be >= min_lift + {LIFT_MARGIN_M} m ({need:g})")

    def validate(self) -> None:
        """Raise a one-line ValueError on an impossible value or combination."""
        require_valid(self)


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
    held_mass_g: float = 0.0
    """What the interlock's load cell weighed (grams; 0 when the interlock did not run)."""
    interlock: str = ""
    """The interlock's verdict (one of :data:`pharmapick.sim.interlock.VERDICTS`; empty when it did not run)."""

    @property
    def reward(self) -> float:
        """+1 on success, -1 otherwise (the paper's force-feedback reward)."""
        return 1.0 if self.success else -1.0


def judge(env: PharmacyPick, cup: SuctionCup, contact: bool, force: float) -> GraspOutcome:
    """Classify the attempt from the boxes' rise and attitude and the cup's force reading."""
    d = env.mj_data
    pos = d.xpos[env.box_body]
    up = d.xmat[env.box_body].reshape(-1, 3, 3)[:, :, 2]
    rise = pos[:, 2] - env.rest_pos[:, 2]
    tilt = np.degrees(np.arccos(np.clip(np.sum(up * env.rest_up, axis=1), -1.0, 1.0)))
    crit = env.criteria
    lifted = np.flatnonzero(rise >= crit.min_lift)
    target_drug = env.slot_drugs[env.target_slot]
    ok_slots = [i for i in range(len(env.slot_drugs)) if env.slot_drugs[i] == target_drug]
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
    boxes = set(env.box_body.tolist())
    touched_box = bool(np.any(np.abs(rise) > 0.003)) or cup.touched_body in boxes or cup.touches_any(boxes)
    reason = "not_lifted" if touched_box else "missed_box"
    return GraspOutcome(False, reason, False, -1, float(max(rise[i], 0.0)), 0.0, force, contact)
