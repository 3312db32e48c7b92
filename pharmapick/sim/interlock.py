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

:func:`verify` works on plain state: the pick as the task set it up (:class:`~pharmapick.sim.state.PickState`),
the load cell's reading, the body the cup's pads are sealed on and the boxes' poses then
(:class:`~pharmapick.sim.state.BoxPoses`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pharmapick.gs1 import PackCode
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.state import BoxPoses, PickState, held_tilt_deg

VERDICTS = ("passed", "weight_mismatch", "code_mismatch", "no_read", "expired", "serial_reused", "double_pick")
"""What the interlock can conclude; only ``passed`` lets the pack be dispensed. ``double_pick``: another pack came up
with the sealed one (riding on it: a light one passes the weight check), as the scan tunnel's side cameras would see
it (modelled from the sim's contacts, not rendered: :meth:`~pharmapick.sim.executor.GraspExecutor.carried_besides`)."""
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


def ambiguous_drugs(catalogue: Catalogue, criteria: GraspCriteria, drug: int, mass_spread: float = 0.0) -> list[int]:
    """Catalogue indices of the other drugs whose mass the load cell cannot tell from ``drug``'s (``mass_spread``:
    the fraction by which a pack's mass may differ from its SKU's, on both drugs)."""
    band = criteria.mass_tolerance_g + NOISE_SIGMAS * criteria.load_cell_noise_g
    mass = catalogue[drug].mass_g
    return [
        i
        for i, d in enumerate(catalogue.drugs)
        if i != drug and abs(d.mass_g - mass) <= band + mass_spread * (d.mass_g + mass)
    ]


def _tilt_deg(pick: PickState, poses: BoxPoses, slot: int) -> float:
    """How far slot's box hangs from a good hold (degrees: :func:`~pharmapick.sim.state.held_tilt_deg`)."""
    return float(held_tilt_deg(poses.rot[slot : slot + 1], pick.rest_up[slot : slot + 1])[0])


def read_code(pick: PickState, poses: BoxPoses, sealed_body: int) -> int:
    """Catalogue index of the pack sealed on the cup (body ``sealed_body``, -1: none) as its code reads, or -1
    (nothing sealed, label tilted away)."""
    slots = np.flatnonzero(pick.box_body == sealed_body)
    if sealed_body < 0 or slots.size == 0:
        return -1
    slot = int(slots[0])
    if _tilt_deg(pick, poses, slot) > pick.criteria.scan_max_tilt_deg:
        return -1
    return int(pick.slot_drugs[slot])


def scan_verdict(pick: PickState, code: PackCode | None) -> str:
    """The verdict on a lifted pack from its GS1 code as the scanner decoded it (printed codes): ``no_read``,
    ``code_mismatch`` (another GTIN), ``expired`` (expiry before ``pick.today``), ``serial_reused`` (a serial this
    cell dispensed before) or ``passed``."""
    if code is None:
        return "no_read"
    if code.gtin != pick.catalogue[pick.target_drug].gtin.zfill(14):
        return "code_mismatch"
    if code.expired(pick.today):
        return "expired"
    if code.serial in pick.dispensed:
        return "serial_reused"
    return "passed"


def verify(
    pick: PickState,
    weight_n: float,
    sealed_body: int,
    poses: BoxPoses,
    rng: np.random.Generator,
    scan: Callable[[int], PackCode | None] | None = None,
) -> InterlockReading:
    """Check a lifted pack weighing ``weight_n`` (N, from the load cell) against the requested drug.

    ``sealed_body``: the body the cup's pads are sealed on (-1: none) and ``poses`` the boxes' poses, for the code
    reader; ``rng``: the episode's interlock stream (one reading-noise draw). ``scan``: with printed codes, the
    scanner (slot -> the code it decodes from the pack's bottom face, or None); then the code decides identity,
    expiry and the serial on every pack that passes the weight check (:func:`scan_verdict`), and a passed pack's
    serial is recorded as dispensed.
    """
    crit = pick.criteria
    requested = pick.target_drug
    mass = weight_n / pick.gravity * 1000.0 + float(rng.normal(0.0, crit.load_cell_noise_g))
    expected = pick.catalogue[requested].mass_g
    if abs(mass - expected) > crit.mass_tolerance_g + pick.mass_spread * expected:
        return InterlockReading(mass, "weight_mismatch")
    if scan is not None:
        slots = np.flatnonzero(pick.box_body == sealed_body)
        code = scan(int(slots[0])) if sealed_body >= 0 and slots.size else None
        verdict = scan_verdict(pick, code)
        drug = pick.catalogue.by_gtin(code.gtin) if code is not None else None
        if verdict == "passed":
            pick.dispensed.add(code.serial)
        return InterlockReading(mass, verdict, scanned=True, scanned_drug=-1 if drug is None else drug)
    if not ambiguous_drugs(pick.catalogue, crit, requested, pick.mass_spread):
        return InterlockReading(mass, "passed")
    drug = read_code(pick, poses, sealed_body)
    if drug < 0:
        return InterlockReading(mass, "no_read", scanned=True)
    return InterlockReading(mass, "passed" if drug == requested else "code_mismatch", scanned=True, scanned_drug=drug)
