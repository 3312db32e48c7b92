"""The mis-pick interlock: before a lifted pack counts as dispensed, check that it is the requested drug.

Two checks, as dispensing robots make them:

1. **Weight.** The wrist load cell weighs what the cup holds once the lift has settled
   (:meth:`~pharmapick.sim.executor.GraspExecutor.weigh`, :meth:`~pharmapick.sim.suction.SuctionCup.held_weight`),
   with Gaussian reading noise of ``criteria.load_cell_noise_g`` drawn per episode; the pack passes when the weight
   is within ``criteria.mass_tolerance_g`` of the requested drug's catalogue mass. Two packs lifted together, or a
   neighbour resting on the held pack, weigh more and fail too.
2. **Code.** Where weight cannot tell the requested drug from another one in the catalogue (their masses within
   the tolerance plus four noise standard deviations, :func:`ambiguous_drugs`; identical masses such as
   ``paracetamol_500`` and ``vitamin_d3`` at 30 g), the pack's code is read, as real robots scan a pack's 2D code.
   Model: the reader identifies the pack the cup's pads are sealed on (sim state a real reader observes through
   the printed code: which pack hangs under the cup, and its identity label) and reads nothing when no pack is
   sealed or the pack's labelled top face is tilted more than ``criteria.scan_max_tilt_deg``. What is not
   modelled: a real reader's no-read rate on a level pack (a no-read here only comes from tilt or no seal), and
   misreads (a 2D code's checksum makes them negligible). A no-read counts as a mismatch: the pack goes back.

A mismatch puts the pack back (:meth:`~pharmapick.sim.executor.GraspExecutor.put_back`); the executor then turns a
lifted wrong pack into ``mispick_caught`` and a rejected right one into ``interlock_rejected``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pharmapick.sim.suction import SuctionCup
    from pharmapick.sim.task import PharmacyPick

VERDICTS = ("passed", "weight_mismatch", "code_mismatch", "no_read")
"""What the interlock can conclude; only ``passed`` lets the pack be dispensed."""
NOISE_SIGMAS = 4.0
"""A wrong drug counts as indistinguishable by weight when its mass is within the tolerance plus this many noise
standard deviations of the requested one: it would pass the weight check with probability above ~3e-5."""


@dataclass
class InterlockReading:
    """What the interlock measured and concluded for one lifted pack."""

    mass_g: float
    """Weighed mass (grams), reading noise included."""
    verdict: str
    """One of :data:`VERDICTS`."""
    scanned: bool = False
    """Whether the pack's code was read (weight alone could not decide)."""
    scanned_drug: int = -1
    """Catalogue index the code read gave (-1: not read)."""

    @property
    def accepted(self) -> bool:
        """True when the pack may be dispensed."""
        return self.verdict == "passed"


def ambiguous_drugs(env: PharmacyPick, drug: int) -> list[int]:
    """Catalogue indices of the other drugs whose mass the load cell cannot tell from ``drug``'s."""
    crit = env.criteria
    band = crit.mass_tolerance_g + NOISE_SIGMAS * crit.load_cell_noise_g
    mass = env.catalogue[drug].mass_g
    return [i for i, d in enumerate(env.catalogue.drugs) if i != drug and abs(d.mass_g - mass) <= band]


def _tilt_deg(env: PharmacyPick, slot: int) -> float:
    """How far slot's box is tilted from its resting attitude (degrees)."""
    up = env.mj_data.xmat[env.box_body[slot]].reshape(3, 3)[:, 2]
    return float(np.degrees(np.arccos(np.clip(up @ env.rest_up[slot], -1.0, 1.0))))


def read_code(env: PharmacyPick, cup: SuctionCup) -> int:
    """Catalogue index of the pack sealed on the cup as its code reads, or -1 (nothing sealed, label tilted away)."""
    _, body = cup.seal()
    slots = np.flatnonzero(env.box_body == body)
    if body < 0 or slots.size == 0:
        return -1
    slot = int(slots[0])
    if _tilt_deg(env, slot) > env.criteria.scan_max_tilt_deg:
        return -1
    return int(env.slot_drugs[slot])


def verify(env: PharmacyPick, cup: SuctionCup, weight_n: float, rng: np.random.Generator) -> InterlockReading:
    """Check a lifted pack weighing ``weight_n`` (N, from the load cell) against the requested drug."""
    crit = env.criteria
    requested = env.target_drug
    g = float(np.linalg.norm(env.mj_model.opt.gravity))
    mass = weight_n / g * 1000.0 + float(rng.normal(0.0, crit.load_cell_noise_g))
    if abs(mass - env.catalogue[requested].mass_g) > crit.mass_tolerance_g:
        return InterlockReading(mass, "weight_mismatch")
    if not ambiguous_drugs(env, requested):
        return InterlockReading(mass, "passed")
    drug = read_code(env, cup)
    if drug < 0:
        return InterlockReading(mass, "no_read", scanned=True)
    return InterlockReading(mass, "passed" if drug == requested else "code_mismatch", scanned=True, scanned_drug=drug)
