"""judge, the interlock's verify and the workspace on plain state: a hand-built PickState and box poses, no task, no
robosuite, no physics. Each case states where the boxes are and what the cup sensed, and the outcome that follows."""

import subprocess
import sys

import numpy as np
import pytest

from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.interlock import read_code, verify
from pharmapick.sim.outcomes import judge
from pharmapick.sim.state import BoxPoses, PickState, TableGeometry
from pharmapick.sim.workspace import Workspace

CAT = Catalogue()
AMOX, METFORMIN = CAT.index("amoxicillin_250"), CAT.index("metformin_850")  # 60 g, 110 g: weight tells them apart
PARACETAMOL, VITAMIN_D3 = CAT.index("paracetamol_500"), CAT.index("vitamin_d3")  # both 30 g: only the code does
BODIES = np.array([7, 8, 9])  # MuJoCo body ids of the three slots' boxes
G = 9.81
TABLE = TableGeometry(np.array([0.0, 0.0, 0.8]), (0.8, 0.8, 0.05))


def _pick(drugs=(AMOX, METFORMIN, AMOX), target=0, **criteria) -> PickState:
    """Three packs resting flat on the table 10 cm apart, slot ``target`` requested."""
    rest = np.array([[-0.1, 0.0, 0.82], [0.0, 0.0, 0.82], [0.1, 0.0, 0.82]])
    return PickState(
        criteria=GraspCriteria(**criteria),
        catalogue=CAT,
        table=TABLE,
        box_body=BODIES.copy(),
        slot_drugs=list(drugs),
        target_slot=target,
        rest_pos=rest,
        rest_up=np.tile([0.0, 0.0, 1.0], (3, 1)),
        gravity=G,
    )


def _tilt_x(deg: float) -> np.ndarray:
    """Rotation about the world x axis by ``deg`` degrees."""
    a = np.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])


def _poses(pick: PickState, rise=(0.0, 0.0, 0.0), tilt_deg=(0.0, 0.0, 0.0)) -> BoxPoses:
    """The packs raised by ``rise`` (m) and tilted about x by ``tilt_deg`` from where they rested."""
    pos = pick.rest_pos + np.array([[0.0, 0.0, r] for r in rise])
    return BoxPoses(pos, np.stack([_tilt_x(t) for t in tilt_deg]))


# ------------------------------------------------------------------------------------------- judge
def test_the_requested_pack_lifted_flat_with_force_is_a_success():
    pick = _pick()
    out = judge(pick, _poses(pick, rise=(0.10, 0.0, 0.0)), contact=True, force=5.0, cup_on_box=True)
    assert (out.success, out.reason, out.mispick, out.lifted_slot) == (True, "success", False, 0)
    assert out.lift_height == pytest.approx(0.10, abs=1e-12) and out.tilt_deg == pytest.approx(0.0, abs=1e-6)
    assert out.force == 5.0 and out.contact and out.reward == 1.0


def test_a_tilted_pack_fails_as_tilted_with_its_angle():
    pick = _pick()  # max_tilt_deg = 20
    out = judge(pick, _poses(pick, rise=(0.10, 0, 0), tilt_deg=(30.0, 0, 0)), True, 5.0, True)
    assert (out.success, out.reason, out.lifted_slot) == (False, "tilted", 0)
    assert out.tilt_deg == pytest.approx(30.0, abs=1e-9)
    assert judge(pick, _poses(pick, rise=(0.10, 0, 0), tilt_deg=(19.0, 0, 0)), True, 5.0, True).success


def test_a_neighbour_tipped_up_but_still_resting_in_the_tote_is_not_lifted():
    pick = _pick()  # slot 0 requested; slot 1 (another drug) raised too, by its end leaning on slot 0
    poses = _poses(pick, rise=(0.10, 0.06, 0), tilt_deg=(0.0, 35.0, 0))
    every_raised = judge(pick, poses, True, 5.0, True)
    assert (every_raised.reason, every_raised.mispick, every_raised.lifted_slot) == ("wrong_drug", True, 1)
    grounded_neighbour = judge(pick, poses, True, 5.0, True, carried=np.array([True, False, False]))
    assert (grounded_neighbour.success, grounded_neighbour.reason, grounded_neighbour.lifted_slot) == (
        True,
        "success",
        0,
    )
    riding = judge(pick, poses, True, 5.0, True, carried=np.array([True, True, False]))  # airborne: a double pick
    assert (riding.reason, riding.mispick) == ("wrong_drug", True)


def test_a_weak_seal_force_fails_as_weak_force():
    pick = _pick()  # min_force = 1 N
    out = judge(pick, _poses(pick, rise=(0.10, 0, 0)), True, 0.5, True)
    assert (out.success, out.reason, out.force) == (False, "weak_force", 0.5)
    assert judge(pick, _poses(pick, rise=(0.10, 0, 0)), True, 1.0, True).success  # at the threshold: enough


def test_the_lift_threshold_is_min_lift():
    pick = _pick()  # min_lift = 5 cm
    assert judge(pick, _poses(pick, rise=(0.0500001, 0, 0)), True, 5.0, True).reason == "success"
    below = judge(pick, _poses(pick, rise=(0.0499, 0, 0)), True, 5.0, True)
    assert below.reason == "not_lifted" and not below.success and below.lifted_slot == -1
    assert below.lift_height == pytest.approx(0.0499, abs=1e-12)


def test_a_pack_of_another_drug_lifted_is_a_mispick():
    pick = _pick()
    out = judge(pick, _poses(pick, rise=(0.0, 0.10, 0.0)), True, 5.0, True)
    assert (out.success, out.reason, out.mispick, out.lifted_slot) == (False, "wrong_drug", True, 1)
    # lifted together with the requested one: still a mis-pick, whichever rose more
    both = judge(pick, _poses(pick, rise=(0.11, 0.06, 0.0)), True, 5.0, True)
    assert (both.reason, both.mispick, both.lifted_slot) == ("wrong_drug", True, 1)


def test_another_pack_of_the_requested_drug_counts_as_the_requested_one():
    pick = _pick()  # slots 0 and 2 both hold amoxicillin
    out = judge(pick, _poses(pick, rise=(0.0, 0.0, 0.10)), True, 5.0, True)
    assert (out.success, out.reason, out.mispick, out.lifted_slot) == (True, "success", False, 2)
    # the requested slot follows target_slot: with metformin requested, the amoxicillin packs are the wrong ones
    other = _pick(target=1)
    assert judge(other, _poses(other, rise=(0.0, 0.0, 0.10)), True, 5.0, True).reason == "wrong_drug"


def test_nothing_lifted_tells_no_contact_missed_box_and_not_lifted_apart():
    pick = _pick()
    still = _poses(pick)
    assert judge(pick, still, contact=False, force=0.0, cup_on_box=False).reason == "no_contact"
    assert judge(pick, still, contact=True, force=0.0, cup_on_box=False).reason == "missed_box"
    assert judge(pick, still, contact=True, force=0.0, cup_on_box=True).reason == "not_lifted"
    # a pack that moved 5 mm was touched even when the cup no longer touches it
    nudged = judge(pick, _poses(pick, rise=(0.0, -0.005, 0.0)), True, 0.0, False)
    assert nudged.reason == "not_lifted" and nudged.lift_height == 0.0  # a drop is not a negative lift


def test_judge_reads_the_criteria_it_is_given():
    pick = _pick(max_tilt_deg=40.0, min_lift=0.12, lift_height=0.15)
    tilted = _poses(pick, rise=(0.13, 0, 0), tilt_deg=(30.0, 0, 0))
    assert judge(pick, tilted, True, 5.0, True).reason == "success"
    assert judge(pick, _poses(pick, rise=(0.10, 0, 0)), True, 5.0, True).reason == "not_lifted"


# ------------------------------------------------------------------------------------------- the interlock
def _weight(mass_g: float) -> float:
    return mass_g / 1000.0 * G


def _quiet(**criteria) -> dict:
    return {"load_cell_noise_g": 0.0, **criteria}  # a noiseless load cell: the weighed mass is the true one


def test_the_requested_mass_passes_without_a_scan():
    pick = _pick(**_quiet())
    reading = verify(pick, _weight(60.0), BODIES[0], _poses(pick), np.random.default_rng(0))
    assert (reading.verdict, reading.accepted, reading.scanned) == ("passed", True, False)
    assert reading.mass_g == pytest.approx(60.0, abs=1e-9)


def test_a_wrong_mass_is_a_weight_mismatch_at_the_tolerance():
    pick = _pick(**_quiet())  # mass_tolerance_g = 4
    rng = np.random.default_rng(0)
    assert verify(pick, _weight(110.0), BODIES[1], _poses(pick), rng).verdict == "weight_mismatch"
    assert verify(pick, _weight(63.9), BODIES[0], _poses(pick), rng).verdict == "passed"
    low = verify(pick, _weight(55.9), BODIES[0], _poses(pick), rng)
    assert (low.verdict, low.accepted, low.scanned) == ("weight_mismatch", False, False)


def test_the_reading_noise_is_one_draw_from_the_given_stream():
    pick = _pick(load_cell_noise_g=1.0, mass_tolerance_g=10.0)
    reading = verify(pick, _weight(60.0), BODIES[0], _poses(pick), np.random.default_rng(42))
    assert reading.mass_g == pytest.approx(60.0 + np.random.default_rng(42).normal(0.0, 1.0), abs=1e-9)


def test_identical_masses_are_told_apart_by_the_code_of_the_sealed_pack():
    drugs = (PARACETAMOL, VITAMIN_D3, PARACETAMOL)
    pick = _pick(drugs, **_quiet())
    rng = np.random.default_rng(0)
    right = verify(pick, _weight(30.0), BODIES[2], _poses(pick), rng)  # another paracetamol pack
    assert (right.verdict, right.scanned, right.scanned_drug) == ("passed", True, PARACETAMOL)
    wrong = verify(pick, _weight(30.0), BODIES[1], _poses(pick), rng)
    assert (wrong.verdict, wrong.accepted, wrong.scanned_drug) == ("code_mismatch", False, VITAMIN_D3)
    for body in (-1, 3):  # nothing sealed; sealed on something that is not a pack
        nothing = verify(pick, _weight(30.0), body, _poses(pick), rng)
        assert (nothing.verdict, nothing.scanned, nothing.scanned_drug) == ("no_read", True, -1)


def test_the_code_reads_only_while_the_label_is_within_the_scan_tilt():
    pick = _pick((PARACETAMOL, VITAMIN_D3, PARACETAMOL), **_quiet())  # scan_max_tilt_deg = 30
    assert read_code(pick, _poses(pick, tilt_deg=(0, 29.0, 0)), BODIES[1]) == VITAMIN_D3
    assert read_code(pick, _poses(pick, tilt_deg=(0, 31.0, 0)), BODIES[1]) == -1
    tilted = verify(pick, _weight(30.0), BODIES[0], _poses(pick, tilt_deg=(40.0, 0, 0)), np.random.default_rng(0))
    assert tilted.verdict == "no_read" and not tilted.accepted


# ------------------------------------------------------------------------------------------- the workspace
def test_the_workspace_is_the_table_inside_its_margin_up_to_its_height():
    table = TableGeometry(np.array([0.1, -0.2, 0.7]), (0.6, 0.4, 0.05))
    ws = Workspace()  # 2 cm margin, 30 cm high, 5 mm slack below the top
    low, high = ws.bounds(table)
    np.testing.assert_allclose(low, [0.1 - 0.28, -0.2 - 0.18, 0.7, -np.pi], atol=1e-12)
    np.testing.assert_allclose(high, [0.1 + 0.28, -0.2 + 0.18, 1.0, np.pi], atol=1e-12)
    assert ws.contains(table, np.array([0.379, -0.021, 0.696, 0.0]))
    assert not ws.contains(table, np.array([0.381, -0.2, 0.8, 0.0]))
    assert not ws.contains(table, np.array([0.1, -0.2, 0.694, 0.0]))
    assert not ws.contains(table, np.array([0.1, -0.2, 1.001, 0.0]))


def test_the_plain_state_modules_load_without_the_task_or_robosuite():
    code = (
        "import sys\n"
        "import pharmapick.sim.interlock, pharmapick.sim.outcomes, pharmapick.sim.state, pharmapick.sim.workspace\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'robosuite' or m == 'pharmapick.sim.task')\n"
        "assert not bad, bad[:5]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
