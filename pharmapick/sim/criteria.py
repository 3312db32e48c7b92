"""When a grasp attempt counts as a success, and what the mis-pick interlock tolerates: :class:`GraspCriteria`.

A leaf config dataclass (it imports only :mod:`pharmapick.validation`): the task fills it into the per-pick state
(:mod:`pharmapick.sim.state`) that :func:`~pharmapick.sim.outcomes.judge` and the interlock read.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from pharmapick.validation import Violation, require_valid, setting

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
    bellows_deg: float = setting(0.0, ge=0, le=45)
    """How far the cup head may tilt to meet a face (degrees; a bellows cup's angle compensation; 0: rigid)."""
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
