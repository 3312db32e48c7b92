"""PharmacyPick: scenes, catalogue validation, camera geometry and seeding."""

import numpy as np
import pytest
import robosuite

from pharmapick.sim.catalogue import Catalogue, DrugSpec
from pharmapick.sim.oracle import top_face_grasp as top_centre_pose
from pharmapick.sim.scenes import SCENES, make_scene, uncovered_target


def test_catalogue_spans_small_to_large():
    cat = Catalogue()
    assert len(cat) >= 8
    vols = [np.prod(d.size_mm) for d in cat.drugs]
    small, large = cat.drugs[int(np.argmin(vols))], cat.drugs[int(np.argmax(vols))]
    assert small.size_mm == (50.0, 30.0, 15.0) and small.mass_g == 15.0
    assert large.size_mm == (130.0, 70.0, 40.0) and large.mass_g == 150.0
    assert all(d.color != d.label_color for d in cat.drugs)  # two-tone: edges inside each box


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"size_mm": (0.0, 30.0, 15.0)}, "outside"),
        ({"size_mm": (500.0, 30.0, 15.0)}, "outside"),
        ({"mass_g": -1.0}, "mass"),
        ({"mass_g": 4000.0, "size_mm": (50.0, 30.0, 15.0)}, "denser"),
    ],
)
def test_impossible_drug_is_a_clear_error(kwargs, match):
    base = dict(name="x", size_mm=(50.0, 30.0, 15.0), mass_g=15.0, color=(1, 0, 0), label_color=(0, 0, 1))
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        Catalogue((DrugSpec(**base),))


def test_unknown_names_list_valid_choices():
    with pytest.raises(ValueError, match="valid scenes: single_drug, multi_drug"):
        make_scene("kitchen")
    with pytest.raises(ValueError, match="valid drugs: paracetamol_500"):
        Catalogue().index("aspirin_xxl")
    with pytest.raises(ValueError, match="valid options"):
        make_scene("multi_drug", n_boxs=3)


@pytest.mark.parametrize("scene", list(SCENES))
def test_scenes_load_and_reset(scene):
    env = robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=0)
    try:
        for _ in range(2):
            env.reset()
            st = env.box_state()
            cfg = SCENES[scene]
            assert len(st["drug"]) == cfg.n_boxes
            assert 0 <= st["target_slot"] < cfg.n_boxes
            if cfg.distinct and not cfg.identical:
                assert len(set(st["drug"])) == cfg.n_boxes
            if cfg.identical:
                assert len(set(st["drug"])) == 1
            # every box rests on the table or on another box, not in the air or under the table
            assert np.all(st["pose"][:, 2] > env.table_z)
            assert np.all(st["pose"][:, 2] < env.table_z + 0.15)
            cap = env.sensing.capture()
            assert cap["rgb"].shape == (256, 256, 3) and cap["depth"].shape == (256, 256)
            visible = set(np.unique(cap["segmentation"])) - {0}
            assert env.target_slot + 1 in visible
    finally:
        env.close()


def test_clutter_is_packed_and_stacked():
    env = robosuite.make("PharmacyPick", robots="Gantry", scene="clutter", seed=0)
    try:
        env.reset()
        st = env.box_state()
        assert len(st["drug"]) >= 8
        bottoms = st["pose"][:, 2] - st["size"][:, 2] / 2
        assert np.sum(bottoms > env.table_z + 0.01) >= 1  # something is stacked on another box
        for _ in range(60):  # once the boxes have settled, nothing lies on the requested pack
            env.reset()
            rng = np.random.default_rng(0)
            target = uncovered_target(env.target_slot, env.rest_pos, env.pick.slot_size, env.cell_model.box_yaws(), rng)
            assert target == env.target_slot
    finally:
        env.close()


def test_camera_geometry_round_trip(gantry_multi):
    """world -> pixel -> (rendered depth) -> world within 2 mm at table height and on box tops."""
    env = gantry_multi
    env.reset()
    cap = env.sensing.capture()
    K, T, depth = cap["intrinsics"], cap["extrinsics"], cap["depth"]
    T_cam_world = np.linalg.inv(T)
    rng = np.random.default_rng(0)
    pts = [np.array([x, y, env.table_z]) for x, y in rng.uniform(-0.18, 0.18, size=(20, 2))]
    for i in range(env.scene.n_boxes):
        pts.append(top_centre_pose(env, i)[0][:3])
    checked = 0
    for p in pts:
        pc = T_cam_world[:3, :3] @ p + T_cam_world[:3, 3]
        u, v = K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2]
        ui, vi = int(round(u)), int(round(v))
        if not (0 <= ui < 256 and 0 <= vi < 256):
            continue
        seg = cap["segmentation"][vi, ui]
        if p[2] == env.table_z and seg != 0:
            continue  # a box covers this table point
        z = depth[vi, ui]
        ray = np.linalg.solve(K, np.array([u, v, 1.0]))
        back = T[:3, :3] @ (ray * z) + T[:3, 3]
        assert np.linalg.norm(back - p) < 0.002, (p, back)
        checked += 1
    assert checked >= 15
    # image origin top-left: +y world (camera looks down, image x right) is up in the image
    assert T[2, 2] < -0.99  # optical axis points down


def test_seeding_is_reproducible():
    outs = []
    for _ in range(2):
        env = robosuite.make("PharmacyPick", robots="Gantry", scene="multi_drug", seed=123)
        run = []
        for _ in range(3):
            env.reset()
            pose = top_centre_pose(env)[0]
            out = env.execute_grasp(pose + np.array([0.004, -0.003, 0.0, 0.1]))
            run.append((env.box_state()["drug"].tolist(), np.round(pose, 6).tolist(), out["reason"]))
            run.append(round(out["lift_height"], 6))
        outs.append(run)
        env.close()
    assert outs[0] == outs[1]


def test_panda_centred_grasp_succeeds():
    """The Panda's joints track IK targets as servos (no OSC): it takes the fast reset, and the scripted grasp at the
    top face's centre lifts the requested pack (``bench env --robot panda``: 1.00 on 300 attempts)."""
    env = robosuite.make("PharmacyPick", robots="Panda", scene="multi_drug", seed=0)
    try:
        wins = 0
        env.reset()
        for _ in range(8):
            env.fast_reset()
            cap = env.sensing.capture()
            # the arm is parked out of the overhead view: only table and boxes are visible
            assert set(np.unique(cap["segmentation"])) <= set(range(env.scene.n_boxes + 1))
            out = env.execute_grasp(top_centre_pose(env)[0])
            wins += out["success"]
        assert wins >= 7
    finally:
        env.close()
