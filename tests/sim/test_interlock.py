"""The mis-pick interlock: a wrong pack lifted is weighed (and, where weight cannot tell, its code read) and put back;
with the interlock off it is dispensed. A requested pack that is covered ends the episode before any motion."""

import mujoco
import numpy as np
import pytest
import robosuite
import torch

from pharmapick.envs import make_env
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.interlock import ambiguous_drugs
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.outcomes import GraspCriteria, GraspOutcome
from pharmapick.sim.stock import CatalogueConfig, make_catalogue

# amoxicillin_250 (60 g) and metformin_850 (110 g) are 50 g apart; paracetamol_500 and vitamin_d3 both weigh 30 g.
DISTINCT = ["amoxicillin_250", "metformin_850"]
SAME_MASS = ["paracetamol_500", "vitamin_d3"]


def _pair(drugs, seed=0, **criteria):
    scene = {"name": "pair", "n_boxes": 2, "drugs": drugs, "target": "first"}
    return robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=seed, criteria=GraspCriteria(**criteria))


@pytest.fixture(scope="module")
def distinct_on():
    env = _pair(DISTINCT)
    yield env
    env.close()


@pytest.fixture(scope="module")
def same_mass_on():
    env = _pair(SAME_MASS)
    yield env
    env.close()


def _rise(env, slot):
    return float(env.mj_data.xpos[env.box_body[slot], 2] - env.rest_pos[slot, 2])


def test_ambiguous_drugs_are_those_within_tolerance_plus_four_sigma():
    cat, crit = Catalogue(), GraspCriteria()
    names = lambda drug: sorted(cat[i].name for i in ambiguous_drugs(cat, crit, cat.index(drug)))  # noqa: E731
    # 4 g tolerance + 4 x 1 g noise = 8 g: 30 g paracetamol vs 25 g omeprazole and 30 g vitamin_d3, not 40 g
    assert names("paracetamol_500") == ["omeprazole_20", "vitamin_d3"]
    assert names("amoxicillin_250") == [] and names("insulin_pen_kit") == []
    assert names("ibuprofen_400") == ["salbutamol_inhaler"]  # 40 g vs 45 g


def test_wrong_pack_is_weighed_caught_and_put_back(distinct_on):
    env = distinct_on
    for _ in range(3):
        env.reset()
        other = 1 - env.target_slot
        wrong_mass = env.catalogue[env.slot_drugs[other]].mass_g
        out = env.execute_grasp(top_face_grasp(env, other)[0])
        assert out["reason"] == "mispick_caught" and out["mispick"] and not out["success"]
        assert GraspOutcome(out["success"], out["reason"]).reward == -1.0
        assert out["interlock"] == "weight_mismatch"
        assert abs(out["held_mass_g"] - wrong_mass) < 4.0  # it weighed the wrong pack (1 g noise)
        assert out["lift_height"] > 0.09  # it had been lifted ~10 cm ...
        assert abs(_rise(env, other)) < 0.005  # ... and is back on the table
        R = env.mj_data.xmat[env.box_body[other]].reshape(3, 3)
        assert np.degrees(np.arccos(np.clip(R[:, 2] @ env.pick.rest_up[other], -1, 1))) < 3.0


def test_interlock_off_dispenses_the_wrong_pack():
    env = _pair(DISTINCT, interlock=False)
    try:
        env.reset()
        other = 1 - env.target_slot
        out = env.execute_grasp(top_face_grasp(env, other)[0])
        assert out["reason"] == "wrong_drug" and out["mispick"] and not out["success"]
        assert out["interlock"] == "" and out["held_mass_g"] == 0.0
        assert _rise(env, other) > 0.09  # still held up: it leaves the bin
    finally:
        env.close()


def test_requested_pack_passes_and_weighs_its_catalogue_mass(distinct_on):
    env = distinct_on
    errors = []
    for _ in range(4):
        env.reset()
        out = env.execute_grasp(top_face_grasp(env)[0])
        assert out["reason"] == "success" and out["interlock"] == "passed"
        errors.append(out["held_mass_g"] - env.catalogue[env.target_drug].mass_g)
        assert _rise(env, env.target_slot) > 0.09  # dispensed: still held
    assert np.max(np.abs(errors)) < 4.0 and np.std(errors) > 0.05  # the 1 g reading noise is drawn


def test_identical_masses_are_told_apart_by_the_code(same_mass_on):
    env = same_mass_on
    env.reset()
    other = 1 - env.target_slot
    wrong = env.execute_grasp(top_face_grasp(env, other)[0])
    assert abs(wrong["held_mass_g"] - 30.0) < 4.0  # weight alone would have let it through
    assert wrong["interlock"] == "code_mismatch" and wrong["reason"] == "mispick_caught"
    assert abs(_rise(env, other)) < 0.005
    env.reset()
    right = env.execute_grasp(top_face_grasp(env)[0])
    assert right["interlock"] == "passed" and right["reason"] == "success"


def test_a_right_pack_the_load_cell_cannot_confirm_is_rejected_not_a_mispick():
    env = _pair(DISTINCT, mass_tolerance_g=0.01)  # 1 g noise against a 0.01 g tolerance: almost never within
    try:
        env.reset()
        out = env.execute_grasp(top_face_grasp(env)[0])
        assert out["reason"] == "interlock_rejected" and not out["success"] and not out["mispick"]
        assert abs(_rise(env, env.target_slot)) < 0.005
    finally:
        env.close()


def test_the_reading_noise_depends_on_seed_and_episode_only(distinct_on):
    env = distinct_on
    masses = []
    for _ in range(2):
        env.reseed(5)
        env.reset()
        masses.append(env.execute_grasp(top_face_grasp(env)[0])["held_mass_g"])
    assert masses[0] == masses[1]


# ------------------------------------------------------------------------------------------- occluded target
def test_a_covered_target_ends_as_target_occluded_before_any_motion(lay_on):
    scene = {"name": "covered", "n_boxes": 2, "drugs": ["eye_drops_5ml", "insulin_pen_kit"], "target": "first"}
    env = make_env(scene, "gantry", seed=0)
    try:
        td = env.reset()
        task = env.task
        assert not task.sensing.target_occluded()
        target = task.target_slot
        lay_on(task, target, 1 - target)  # the 130 x 70 mm kit on the 50 x 30 mm eye drops
        assert task.sensing.target_occluded()
        hand = task.executor.joint_qpos
        before = task.mj_data.qpos[hand].copy(), task.mj_data.time
        pose, _, _ = top_face_grasp(task, 1 - target)
        td["action"] = torch.tensor(pose, dtype=torch.float32)
        nxt = env.step(td)["next"]
        assert env.last_outcome["reason"] == "target_occluded" and float(nxt["reward"]) == -1.0
        assert not bool(nxt["outcome", "mispick"])
        np.testing.assert_array_equal(task.mj_data.qpos[hand], before[0])  # the robot never moved
        assert task.mj_data.time == before[1]
    finally:
        env.close()


def test_a_partly_covered_target_with_room_for_the_cup_is_attempted(lay_on):
    scene = {"name": "half", "n_boxes": 2, "drugs": ["insulin_pen_kit", "eye_drops_5ml"], "target": "first"}
    env = robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=0)
    try:
        env.reset()
        target = env.target_slot
        lay_on(env, target, 1 - target)  # the small eye drops on the big kit: most of the kit's top still shows
        env.sensing.capture()
        assert not env.sensing.target_occluded()
    finally:
        env.close()


def _lean(task, slot: int, degrees: float) -> None:
    """Tilt slot's pack ``degrees`` about its short axis, its lower edge on the table (held there, not settled)."""
    d, pick = task.mj_data, task.pick
    a = task.cell_model.box_qpos[slot]
    hx, _, hz = pick.slot_size[slot] / 2
    t = np.radians(degrees)
    d.qpos[a + 2] = task.table_z + hx * np.sin(t) + hz * np.cos(t) + 0.001
    d.qpos[a + 3 : a + 7] = (np.cos(t / 2), 0.0, np.sin(t / 2), 0.0)
    mujoco.mj_forward(task.mj_model, d)
    task.sensing.capture()


def test_an_inclined_top_face_the_cup_seals_on_is_pickable_and_a_pack_on_its_edge_is_not():
    # A pack resting on a neighbour's edge shows its whole top face, inclined: judged on the face's plane (not on a
    # band below its highest corner, which left a 12 mm sliver of a 20-degree kit and called it covered).
    scene = {"name": "lean", "n_boxes": 1, "drugs": ["insulin_pen_kit"], "target": "first"}
    env = robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=0)
    try:
        env.reset()
        slot = env.target_slot
        for degrees, pickable in ((0.0, True), (20.0, True), (40.0, False)):
            _lean(env, slot, degrees)
            assert env.sensing.pickable_slots() == ([slot] if pickable else []), degrees
            face = env.sensing._faces.get(slot)
            seen = 0 if face is None else int(face.sum())
            assert (seen > 200) == pickable, (degrees, seen)  # the whole face, or none
    finally:
        env.close()


def test_catalogue_masses_are_what_the_interlock_compares():
    cat = Catalogue()
    assert cat[cat.index("paracetamol_500")].mass_g == cat[cat.index("vitamin_d3")].mass_g == 30.0


def test_the_panda_weighs_puts_back_and_dispenses_too():
    scene = {"name": "pair", "n_boxes": 2, "drugs": DISTINCT, "target": "first"}
    env = robosuite.make("PharmacyPick", robots="Panda", scene=scene, seed=0)
    try:
        env.reset()
        right = env.execute_grasp(top_face_grasp(env)[0])
        assert right["reason"] == "success" and abs(right["held_mass_g"] - env.catalogue[env.target_drug].mass_g) < 4
        env.reset()
        other = 1 - env.target_slot
        wrong = env.execute_grasp(top_face_grasp(env, other)[0])
        assert wrong["reason"] == "mispick_caught" and wrong["interlock"] == "weight_mismatch"
        assert abs(_rise(env, other)) < 0.005
    finally:
        env.close()


def test_an_off_centre_hold_weighs_what_it_holds():
    """A pad on the pack's rim pulls along a leaning contact normal: the load cell still reads the pack's mass."""
    env = robosuite.make(
        "PharmacyPick", robots="Gantry", scene="single_drug", seed=0, criteria=GraspCriteria(load_cell_noise_g=0.0)
    )
    try:
        env.scene.drugs = ["omeprazole_20"]  # 80 x 40 mm, 25 g
        for frac in (0.0, 0.7):
            env.reset()
            pose, R, size = top_face_grasp(env)
            pose[:2] += R[:2, 1] * frac * size[1] / 2  # 0.7: 14 mm off the long axis, the outer pad on the rim
            out = env.execute_grasp(pose)
            assert out["reason"] == "success" and abs(out["held_mass_g"] - 25.0) < 0.5, (frac, out)
    finally:
        env.close()


def test_a_pack_the_scan_passed_that_then_failed_its_attempt_keeps_its_serial_undispensed(monkeypatch):
    """Judged again after the weighing (a wrong pack that rode up fell back) an attempt may end failed although the
    scan passed its pack: the pack stays, and the next pick of it must not read as a reused serial (one pack of a
    2,000-episode tote evaluation was refused 11 times so)."""
    stock = make_catalogue(CatalogueConfig(source="generated"))
    env = robosuite.make("PharmacyPick", robots="Gantry", scene="multi_drug", catalogue=stock, seed=0)
    try:
        env.reset()
        ex = env.executor
        real = ex._interlock

        def passed_then_failed(out):
            real(out)
            assert out.interlock == "passed" and env.pick.dispensed  # the scan recorded the serial ...
            out.success, out.reason = False, "tilted"

        monkeypatch.setattr(ex, "_interlock", passed_then_failed)
        failed = env.execute_grasp(top_face_grasp(env)[0])
        assert failed["reason"] == "tilted" and not env.pick.dispensed  # ... and it is taken back
        monkeypatch.setattr(ex, "_interlock", real)
        env.reset()
        again = env.execute_grasp(top_face_grasp(env)[0])
        assert again["interlock"] == "passed" and again["reason"] == "success" and len(env.pick.dispensed) == 1
    finally:
        env.close()
