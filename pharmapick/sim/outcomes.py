"""What a grasp attempt did: the outcome vocabulary (:data:`REASONS`), :class:`GraspOutcome` and :func:`judge`.

Success needs the requested drug lifted >= ``criteria.min_lift``, hanging within ``max_tilt_deg`` (of the attitude it
rested in, or square under the cup: :func:`~pharmapick.sim.state.held_tilt_deg`) and the cup's
normal-force sensor above ``min_force`` (force alone misleads: a box hanging by one edge can read a large
force), and, with ``criteria.interlock`` on, the mis-pick interlock's confirmation (:mod:`pharmapick.sim.interlock`).
Lifting a pack of any other drug is a mis-pick: ``wrong_drug`` when it is dispensed (no interlock, or the interlock
let it through), ``mispick_caught`` when the interlock caught it and put it back. Any pack of the requested drug
counts as the requested one (a dispensing error is the wrong drug, not another pack of the right one).

:func:`judge` works on plain state: the pick as the task set it up (:class:`~pharmapick.sim.state.PickState`), the
boxes' poses now (:class:`~pharmapick.sim.state.BoxPoses`) and what the cup sensed. The criteria themselves live in
:mod:`pharmapick.sim.criteria` (re-exported here).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pharmapick.sim.criteria import LIFT_MARGIN_M, GraspCriteria
from pharmapick.sim.faults import FAULT_REASONS
from pharmapick.sim.state import BoxPoses, PickState, held_tilt_deg

__all__ = [
    "LIFT_MARGIN_M",
    "MISPICK_REASONS",
    "REASONS",
    "REASON_CODE",
    "GraspCriteria",
    "GraspOutcome",
    "judge",
]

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
    "expired_rejected",
    "code_unread",
    *FAULT_REASONS,
    "moved_aside",
)
"""Outcome reasons, in code order (new ones are appended: a code keeps its meaning in older logs).

``wrong_drug``: a pack of another drug was lifted and dispensed; ``mispick_caught``: it was lifted, the interlock
caught it and put it back (a near-miss); ``interlock_rejected``: the requested drug was lifted but the interlock did
not confirm it (a neighbour dragged along that rose less than ``min_lift``, or a false alarm; put back);
``target_occluded``: no pack of the requested drug shows a spot of its top face where the cup fits, so nothing was
attempted; ``perception_failed``: perception found no candidate for it. With printed codes (``catalogue=generated``):
``expired_rejected``: the only packs of the requested drug read, or the lifted one as the interlock's scanner read
it, are expired (put back: an expired pack is never dispensed); ``code_unread``: no pack's code read as the
requested drug, so nothing was attempted (a code is never guessed). The faults' reasons
(:data:`~pharmapick.sim.faults.FAULT_REASONS`) follow: a fault ended the attempt (nothing dispensed).
``moved_aside``: every pack of the requested drug was covered or leaned past the seal, and the cell moved a pack
lying on one (or holding it up) to a free spot of the tote (:mod:`~pharmapick.sim.cell.clearing`); the request's
next motion picks from what that left (``scene.move_aside``)."""
MISPICK_REASONS = ("wrong_drug", "mispick_caught")
"""The reasons of an attempt that lifted a wrong pack (``GraspOutcome.mispick``): dispensed, caught."""
REASON_CODE = {r: i for i, r in enumerate(REASONS)}
FINAL_REASONS = ("success", "wrong_drug", "target_occluded", "code_unread", "perception_failed", "expired_rejected")
"""Outcomes after which a request is not tried again (:attr:`SceneConfig.motions_per_request
<pharmapick.sim.scenes.SceneConfig.motions_per_request>`): served, a wrong pack dispensed, or nothing the robot could
attempt (nothing of the drug to grasp, no code of it read, only expired packs of it): another look at the same
scene would see the same."""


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


def judge(
    pick: PickState,
    poses: BoxPoses,
    contact: bool,
    force: float,
    cup_on_box: bool,
    carried: np.ndarray | None = None,
) -> GraspOutcome:
    """Classify the attempt from the boxes' rise and attitude and what the cup sensed.

    ``contact``: the cup touched something during the descent; ``force``: the load cell's reading after the lift (N);
    ``cup_on_box``: the cup sealed on or touches a box (tells ``not_lifted`` from ``missed_box``, with any box moved);
    ``carried`` [N] bool: which packs rest on nothing that stands (:meth:`CellModel.grounded
    <pharmapick.sim.cell.model.CellModel.grounded>`): a pack raised >= ``min_lift`` but still resting in the tote
    (tipped up by the one the cup holds) is not lifted; None: every raised pack is.
    """
    pos = poses.pos
    rise = pos[:, 2] - pick.rest_pos[:, 2]
    tilt = held_tilt_deg(poses.rot, pick.rest_up)
    crit = pick.criteria
    raised = rise >= crit.min_lift
    lifted = np.flatnonzero(raised if carried is None else raised & np.asarray(carried, bool))
    target_drug = pick.slot_drugs[pick.target_slot]
    ok_slots = [i for i in range(len(pick.slot_drugs)) if pick.slot_drugs[i] == target_drug]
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
    touched_box = bool(np.any(np.abs(rise) > 0.003)) or cup_on_box
    reason = "not_lifted" if touched_box else "missed_box"
    return GraspOutcome(False, reason, False, -1, float(max(rise[i], 0.0)), 0.0, force, contact)
