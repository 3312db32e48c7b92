"""Grasp physics: centred grasps lift every drug; off-box, over-the-rim and too-heavy grasps fail."""

import numpy as np
import pytest
import robosuite

from pharmapick.sim.catalogue import Catalogue, DrugSpec
from pharmapick.sim.oracle import top_face_grasp as top_centre_pose
from pharmapick.sim.outcomes import GraspCriteria


@pytest.mark.parametrize("name", Catalogue().names)
def test_centred_grasp_lifts_each_drug(gantry_single, name):
    env = gantry_single
    env.scene.drugs = [name]
    for _ in range(2):
        env.reset()
        assert env.catalogue[env.target_drug].name == name
        pose, _, _ = top_centre_pose(env)
        out = env.execute_grasp(pose)
        assert out["success"], out
        assert out["reason"] == "success"
        assert out["lift_height"] >= 0.09  # lifted ~10 cm (>= 5 cm required)
        assert out["tilt_deg"] < 5.0
        assert out["force"] >= env.criteria.min_force
    env.scene.drugs = None


def test_grasp_on_table_beside_box_fails(gantry_single):
    env = gantry_single
    env.reset()
    pose, R, size = top_centre_pose(env)
    side = R[:2, 1] / np.linalg.norm(R[:2, 1])
    beside = pose.copy()
    beside[:2] += side * (size[1] / 2 + 0.03)  # 3 cm off the box's long edge, on the table
    beside[2] = env.table_z
    out = env.execute_grasp(beside)
    assert not out["success"]
    assert out["reason"] in ("missed_box", "no_contact")
    assert not out["mispick"]


@pytest.mark.parametrize("frac", [1.0, 1.2])
def test_grasp_over_the_rim_fails(gantry_single, frac):
    """Cup centre on (or past) the long edge: the lip cannot seal, the box is not held flat."""
    env = gantry_single
    fails = 0
    for _ in range(6):
        env.reset()
        pose, R, size = top_centre_pose(env)
        off = pose.copy()
        off[:2] += R[:2, 1] * frac * size[1] / 2
        out = env.execute_grasp(off)
        fails += not out["success"]
    assert fails == 6


def test_suction_off_releases(gantry_single):
    env = gantry_single
    env.reset()
    pose, _, _ = top_centre_pose(env)
    out = env.execute_grasp(pose)
    assert out["success"]
    ex = env.executor
    body = env.box_body[env.target_slot]
    z_held = env.sim.data.xpos[body][2]
    ex.release(steps=150)
    z_after = env.sim.data.xpos[body][2]
    assert z_held - z_after > 0.05  # it fell back towards the table
    assert abs(z_after - env.rest_pos[env.target_slot, 2]) < 0.03


def test_too_heavy_box_fails():
    """A 1.2 kg box (11.8 N) is beyond the 10 N cup; the same box at 100 g is lifted."""
    heavy = DrugSpec("lead_brick", (100.0, 60.0, 40.0), 1200.0, (0.5, 0.5, 0.5), (0.9, 0.9, 0.1))
    light = DrugSpec("feather", (100.0, 60.0, 40.0), 100.0, (0.5, 0.5, 0.5), (0.9, 0.9, 0.1))
    env = robosuite.make(
        "PharmacyPick", robots="Gantry", scene="single_drug", catalogue=Catalogue((heavy, light)), seed=0
    )
    try:
        for name, expect in (("lead_brick", False), ("feather", True)):
            env.scene.drugs = [name]
            env.reset()
            out = env.execute_grasp(top_centre_pose(env)[0])
            assert out["success"] is expect, (name, out)
            if not expect:
                assert out["reason"] in ("not_lifted", "weak_force", "tilted")
    finally:
        env.close()


def test_force_threshold_is_respected():
    """The same held box passes at the default threshold and fails as weak_force above what the cup reads."""
    env = robosuite.make(
        "PharmacyPick", robots="Gantry", scene="single_drug", criteria=GraspCriteria(min_force=50.0), seed=3
    )
    try:
        env.reset()
        out = env.execute_grasp(top_centre_pose(env)[0])
        assert out["lift_height"] > 0.05 and out["tilt_deg"] < 5
        assert out["reason"] == "weak_force" and not out["success"]
        assert 0.0 < out["force"] < 50.0
    finally:
        env.close()


def test_mispick_is_detected(gantry_multi):
    """A wrong pack lifted is a mis-pick; the interlock (on by default) catches it (tests/sim/test_interlock.py)."""
    env = gantry_multi
    env.reset()
    other = next(i for i in range(env.scene.n_boxes) if i != env.target_slot)
    out = env.execute_grasp(top_centre_pose(env, other)[0])
    assert not out["success"]
    assert out["mispick"] and out["reason"] == "mispick_caught"
    assert out["lifted_slot"] == other


def test_identical_pair_either_box_counts():
    env = robosuite.make("PharmacyPick", robots="Gantry", scene="identical_pair", seed=4)
    try:
        env.reset()
        assert env.slot_drugs[0] == env.slot_drugs[1]
        other = 1 - env.target_slot
        out = env.execute_grasp(top_centre_pose(env, other)[0])
        assert out["success"] and not out["mispick"]
    finally:
        env.close()


def test_out_of_workspace_is_a_failed_episode(gantry_single):
    env = gantry_single
    env.reset()
    for pose in ([2.0, 0.0, env.table_z, 0.0], [0.0, 0.0, env.table_z + 1.0, 0.0]):
        out = env.execute_grasp(pose)
        assert out["reason"] == "out_of_workspace" and not out["success"]
    out = env.execute_grasp([np.nan, 0.0, env.table_z, 0.0])
    assert out["reason"] == "invalid_action"


def test_unstable_physics_is_a_failed_episode_and_env_recovers(gantry_single):
    env = gantry_single
    env.reset()
    box = env.cell_model.box_qvel[0]
    env.sim.data.qvel[box : box + 3] = 1e9  # blow the box up
    out = env.execute_grasp(top_centre_pose(env)[0])
    assert out["reason"] == "unstable_physics" and not out["success"]
    env.reset()
    out = env.execute_grasp(top_centre_pose(env)[0])
    assert out["success"], out
