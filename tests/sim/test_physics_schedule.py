"""The cheaper per-attempt work: the settle stops once the boxes are at rest, the occlusion check segments only where
the requested packs are, a colour-only render; each keeps what it replaces (``python -m pharmapick.bench physics``
measures the outcome agreement on 1,000 scenes per scene kind)."""

from dataclasses import replace

import numpy as np
import pytest
import robosuite

import pharmapick.sim.task  # noqa: F401
from pharmapick.sim.camera import geometric_segmentation
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.scenes import SCENES
from pharmapick.training.config import randomization_preset


def _clutter(rest_speed: float, segmentation: str = "geometric"):
    scene = replace(SCENES["clutter"], rest_speed=rest_speed)
    return robosuite.make(
        "PharmacyPick",
        robots="Gantry",
        scene=scene,
        seed=0,
        cell=CellConfig(segmentation=segmentation, randomization=randomization_preset("standard")),
    )


def test_the_clutter_settle_stops_at_rest_and_the_scatter_one_is_unchanged():
    env = _clutter(0.0005)
    whole = _clutter(0.0)
    try:
        steps, moved = [], []
        for i in range(6):
            for e in (env, whole):
                e.seeds.episode_index = i
                e.fast_reset()
            steps.append(env.placement.settle_steps)
            assert whole.placement.settle_steps == 150
            # The same packs end where the whole settle leaves them, to well under a millimetre.
            moved.append(np.abs(env.rest_pos - whole.rest_pos).max())
        # Packs still creeping at 150 steps (a stacked one sliding off) get the whole settle; the others stop early.
        assert all(10 <= s <= 150 for s in steps) and sum(s < 150 for s in steps) >= 2, steps
        assert max(moved) < 2e-3, moved
    finally:
        env.close()
        whole.close()


@pytest.mark.parametrize("rest_speed", [0.0, 0.0005, 1.0])
def test_multi_drug_settles_its_ten_steps_whatever_the_rest_speed(gantry_multi, rest_speed):
    kept = gantry_multi.scene.rest_speed
    try:
        gantry_multi.scene.rest_speed = rest_speed  # even packs "at rest" at once get the first 10-step check
        gantry_multi.fast_reset()
        assert gantry_multi.placement.settle_steps == 10
    finally:
        gantry_multi.scene.rest_speed = kept


def test_the_occlusion_check_segments_the_requested_packs_as_the_full_segmentation_does():
    full = _clutter(0.0005, "geometric")
    lean = _clutter(0.0005, "none")
    try:
        for i in range(12):
            for e in (full, lean):
                e.seeds.episode_index = i
                e.fast_reset()
                e.sensing.capture()
            assert full.sensing.target_occluded() == lean.sensing.target_occluded()
            cap = lean.sensing.last_capture
            d = lean.mj_data
            pos, rot = d.xpos[lean.box_body], d.xmat[lean.box_body].reshape(-1, 3, 3)
            seg = geometric_segmentation(
                cap["depth"], cap["intrinsics"], cap["extrinsics"], pos, rot, lean.pick.slot_size / 2, lean.table_z
            )
            for slot in np.flatnonzero(np.array(lean.slot_drugs) == lean.target_drug):
                face = lean.sensing._segmented_face(slot, cap["depth"], cap["intrinsics"], cap["extrinsics"])
                assert face.sum() > 0
                np.testing.assert_array_equal(face, seg == slot + 1)
    finally:
        full.close()
        lean.close()


def test_a_region_of_the_geometric_segmentation_is_that_region_of_the_whole(gantry_multi):
    env = gantry_multi
    env.fast_reset()
    cap = env.sensing.capture()
    d = env.mj_data
    args = (cap["depth"], cap["true_intrinsics"], cap["true_extrinsics"], d.xpos[env.box_body])
    rest = (d.xmat[env.box_body].reshape(-1, 3, 3), env.pick.slot_size / 2, env.table_z)
    whole = geometric_segmentation(*args, *rest)
    part = geometric_segmentation(*args, *rest, region=(60, 200, 40, 180))
    assert whole[60:200, 40:180].any()
    np.testing.assert_array_equal(part[60:200, 40:180], whole[60:200, 40:180])
    assert not part[:60].any() and not part[:, :40].any() and not part[200:].any() and not part[:, 180:].any()


def test_a_colour_only_render_is_the_same_picture(gantry_multi):
    env = gantry_multi
    env.fast_reset()
    env.sensing.capture()
    rgb, depth, _ = env.sensing.camera.render(env.mj_data, segmentation=False)
    rgb_only, none, _ = env.sensing.camera.render(env.mj_data, segmentation=False, depth=False)
    assert none is None and depth is not None
    np.testing.assert_array_equal(rgb, rgb_only)


@pytest.mark.parametrize("robot", ["Gantry", "Panda"])
def test_the_camera_leaves_out_the_parked_robot_and_sees_the_same_picture(robot):
    """The robot's meshes are out of the camera's geom group: parked out of view, drawing them changes no pixel."""
    env = robosuite.make("PharmacyPick", robots=robot, scene="multi_drug", seed=0)
    try:
        m = env.mj_model
        hidden = [
            g for g in range(m.ngeom) if m.geom_group[g] == 2 and m.body(m.geom_bodyid[g]).name.startswith("robot0_")
        ]
        assert hidden
        env.fast_reset()
        lean = env.sensing.capture()
        m.geom_group[hidden] = 1  # draw the robot again
        full = env.sensing.capture()
        np.testing.assert_array_equal(lean["rgb"], full["rgb"])
        np.testing.assert_array_equal(lean["depth"], full["depth"])
    finally:
        env.close()


def test_a_pack_outside_the_picture_has_no_visible_face(gantry_multi):
    env = gantry_multi
    env.fast_reset()
    cap = env.sensing.capture()
    d, slot = env.mj_data, env.target_slot
    b = env.box_body[slot]
    kept = d.xpos[b].copy()
    try:
        d.xpos[b, :2] += 5.0  # far beyond the table and the camera's view
        face = env.sensing._segmented_face(slot, cap["depth"], cap["true_intrinsics"], cap["true_extrinsics"])
        assert face.shape == cap["depth"].shape and not face.any()
    finally:
        d.xpos[b] = kept
