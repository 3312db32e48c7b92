"""Domain randomization and the cell's calibration: reproducible draws, the clean cell untouched, the expected
direction of each change, one-line errors, and a calibration that recovers a known camera pose."""

from dataclasses import replace

import numpy as np
import pytest
import robosuite

import pharmapick.sim.task  # noqa: F401
from pharmapick.sim.calibration import Calibration, rotation_error_deg
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.interlock import ambiguous_drugs
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.randomization import DRAW_FIELDS, RandomizationConfig, label_art, neutral_summary
from pharmapick.training.config import compose_config, randomization_preset
from pharmapick.validation import validate


def _task(seed=0, scene="multi_drug", **randomization):
    cell = CellConfig(randomization=RandomizationConfig.from_any(randomization or None))
    return robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=seed, cell=cell)


def _episodes(task, n):
    out = []
    for _ in range(n):
        task.fast_reset()
        cap = task.sensing.capture()
        out.append((cap, task.randomization_summary(), task.box_state(), list(task.slot_drugs), task.target_slot))
    return out


@pytest.fixture(scope="module")
def standard():
    return randomization_preset("standard")


def test_same_seed_same_draws_and_episodes_differ(standard):
    a, b = _task(3, **vars(standard)), _task(3, **vars(standard))
    try:
        ea, eb = _episodes(a, 3), _episodes(b, 3)
    finally:
        a.close(), b.close()
    for (ca, sa, *_), (cb, sb, *_) in zip(ea, eb, strict=True):
        assert sa == sb
        assert np.array_equal(ca["rgb"], cb["rgb"]) and np.array_equal(ca["depth"], cb["depth"])
        assert np.array_equal(ca["extrinsics"], cb["extrinsics"])
    assert ea[0][1]["light_scale"] != ea[1][1]["light_scale"]
    assert ea[0][1]["exposure"] != ea[1][1]["exposure"]
    # The cell's mounting is the same for every pick of one seed; the vibration on top of it is not.
    assert ea[0][1]["camera_mount_mm"] == ea[2][1]["camera_mount_mm"] > 0
    assert ea[0][1]["camera_offset_mm"] != ea[1][1]["camera_offset_mm"]
    assert set(ea[0][1]) == set(DRAW_FIELDS)


def test_an_episode_index_reproduces_its_draws(standard):
    """What an exact resume relies on: episode e's draws depend on (seed, e) only."""
    a, b = _task(4, **vars(standard)), _task(4, **vars(standard))
    try:
        a.reseed(4)  # robosuite's constructor ran a reset: start both counts at episode 0
        ea = _episodes(a, 4)
        b.reseed(4)
        b.seeds.episode_index = 2
        eb = _episodes(b, 2)
    finally:
        a.close(), b.close()
    for (ca, sa, *_), (cb, sb, *_) in zip(ea[2:], eb, strict=True):
        assert sa == sb and np.array_equal(ca["rgb"], cb["rgb"]) and np.array_equal(ca["depth"], cb["depth"])


def test_none_builds_no_randomizer_and_keeps_the_scenes(standard):
    clean, rand = _task(5), _task(5, **vars(standard))
    try:
        assert clean.placement.randomizer is None and clean.randomization_summary() == neutral_summary()
        ec, er = _episodes(clean, 4), _episodes(rand, 4)
    finally:
        clean.close(), rand.close()
    for (cc, _, bc, dc, tc), (cr, _, br, dr, tr) in zip(ec, er, strict=True):
        # Randomization draws from its own streams: same drugs, request and (to a pack's size change) poses.
        assert dc == dr and tc == tr
        assert np.allclose(bc["pose"][:, :2], br["pose"][:, :2], atol=0.003)
        assert np.abs(bc["size"] - br["size"]).max() <= 0.001 + 1e-9
        assert not np.array_equal(cc["rgb"], cr["rgb"])


def test_a_darker_light_gives_a_darker_picture_and_exposure_scales_it():
    clean, dim, under = (
        _task(6),
        _task(6, light_scale=(0.5, 0.5), ambient_scale=(0.5, 0.5)),
        _task(6, exposure=(0.7, 0.7)),
    )
    try:
        (c, *_), (d, *_), (u, *_) = _episodes(clean, 1)[0], _episodes(dim, 1)[0], _episodes(under, 1)[0]
    finally:
        clean.close(), dim.close(), under.close()
    mean = lambda cap: float(cap["rgb"].astype(float).mean())  # noqa: E731
    assert mean(d) < 0.7 * mean(c)
    assert mean(u) == pytest.approx(0.7 * mean(c), rel=0.03)


def test_depth_sensor_noise_holes_and_quantisation():
    clean, noisy = _task(7), _task(7, depth_noise=0.004, depth_quantum_m=0.001, depth_holes=(3, 3))
    try:
        (c, *_), (n, s, *_) = _episodes(clean, 1)[0], _episodes(noisy, 1)[0]
    finally:
        clean.close(), noisy.close()
    valid = n["depth"] > 0
    assert 0 < s["depth_invalid"] == pytest.approx(1 - valid.mean())
    err = (n["depth"] - c["depth"])[valid]
    # sigma = 0.004 z^2 = 2.1 mm at the table's ~0.72 m, plus up to 0.5 mm of quantisation
    assert 0.0015 < float(err.std()) < 0.003
    steps = n["depth"][valid] / 0.001
    assert np.allclose(steps, np.rint(steps), atol=1e-3)
    assert np.array_equal(c["segmentation"], n["segmentation"])  # the truth is the clean render's


def test_label_art_is_fixed_per_drug_and_variant():
    a = label_art("paracetamol_500", (0.9, 0.9, 0.9), (0.8, 0.1, 0.1), (0.1, 0.1, 0.1), 3)
    assert a == label_art("paracetamol_500", (0.9, 0.9, 0.9), (0.8, 0.1, 0.1), (0.1, 0.1, 0.1), 3)
    assert a != label_art("paracetamol_500", (0.9, 0.9, 0.9), (0.8, 0.1, 0.1), (0.1, 0.1, 0.1), 11)
    assert label_art("x", (0, 0, 0), (0, 0, 0), (0, 0, 0), 0).label_frac == (0.80, 0.70)  # variant 0: the catalogue's


def test_packs_heavier_within_their_sku_pass_the_interlock_and_the_oracle_succeeds(standard):
    task = _task(8, **vars(replace(standard, calibration="truth")))
    try:
        outcomes = []
        for _ in range(12):
            task.fast_reset()
            outcomes.append(task.execute_grasp(top_face_grasp(task)[0]))
        scales = task.placement.pick_draw.mass_scale
    finally:
        task.close()
    assert [o["reason"] for o in outcomes].count("success") >= 11
    assert np.ptp(scales) > 0.01
    # The weight band widens by the SKU's spread on both drugs: more drugs become ambiguous, never fewer.
    cat, crit = task.catalogue, task.criteria
    for d in range(len(cat)):
        assert set(ambiguous_drugs(cat, crit, d)) <= set(ambiguous_drugs(cat, crit, d, 0.05))


def test_every_randomization_field_is_validated_in_one_line():
    def problems(*overrides):
        return [str(v) for v in validate(compose_config(["randomization=standard", *overrides]))]

    assert problems() == []
    assert problems("env.randomization.light_scale=[1.2,0.5]") == [
        "env.randomization.light_scale=[1.2,0.5]: must be [low, high] with low <= high"
    ]
    assert problems("env.randomization.rgb_noise=-1") == ["env.randomization.rgb_noise=-1.0: must be in [0, 50]"]
    assert problems("env.randomization.calibration=camera.yaml") == [
        "env.randomization.calibration=camera.yaml: must be one of truth, estimate or a .json path"
    ]
    with pytest.raises(ValueError, match="unknown randomization option"):
        RandomizationConfig.from_any({"light": 1})
    for name in ("none", "standard", "shifted"):
        assert validate(compose_config([f"randomization={name}"])) == []
    assert not randomization_preset("none").active and randomization_preset("shifted").active


def test_calibration_recovers_a_known_pose_within_its_stated_error(tmp_path):
    task = _task(9, camera_mount_mm=10.0, camera_mount_deg=2.0, camera_fovy_deg=2.0, calibration="estimate")
    try:
        task.fast_reset()
        cap = task.sensing.capture()
        calib = task.sensing.calibration
        mount = task.randomization_summary()["camera_mount_deg"]
        true_T = task.sensing.camera.extrinsics(task.mj_data)
        true_K = task.sensing.camera.intrinsics
    finally:
        task.close()
    assert mount > 0.5  # the camera really is mounted off its design pose
    assert calib.views >= 5 and calib.reprojection_px < 0.5
    assert calib.error["position_mm"] < 3.0 and calib.error["rotation_deg"] < 0.2 and calib.error["focal_pct"] < 1.0
    # What perception is told is the calibration, close to (and not exactly) the truth.
    assert np.linalg.norm(cap["extrinsics"][:3, 3] - true_T[:3, 3]) < 0.004
    assert rotation_error_deg(cap["extrinsics"][:3, :3], true_T[:3, :3]) < 0.25
    assert abs(cap["intrinsics"][0, 0] / true_K[0, 0] - 1) < 0.01
    assert not np.array_equal(cap["extrinsics"], true_T)
    # A calibration file round-trips, and a broken one is one line.
    path = calib.save(tmp_path / "cell.json")
    loaded = Calibration.load(path)
    assert np.allclose(loaded.T_world_cam, calib.T_world_cam) and np.allclose(loaded.K, calib.K)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="is not a calibration JSON"):
        Calibration.load(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="not found"):
        Calibration.load(tmp_path / "missing.json")


def test_a_miscalibration_moves_only_the_pose_perception_is_told():
    clean, wrong = _task(10), _task(10, calibration_error_mm=10.0, calibration_error_deg=1.0)
    try:
        (c, *_), (w, *_) = _episodes(clean, 1)[0], _episodes(wrong, 1)[0]
    finally:
        clean.close(), wrong.close()
    assert np.array_equal(c["rgb"], w["rgb"]) and np.array_equal(c["depth"], w["depth"])
    assert np.linalg.norm(w["extrinsics"][:3, 3] - c["extrinsics"][:3, 3]) == pytest.approx(0.010)
    assert rotation_error_deg(w["extrinsics"][:3, :3], c["extrinsics"][:3, :3]) == pytest.approx(1.0)


def test_a_cells_calibration_depends_on_the_cell_alone(standard):
    """What keeps a resume exact under calibration=estimate: a run resumed at episode 3 is told the camera an
    uninterrupted one was (the calibration renders under the cell's nominal lights and its own noise stream)."""
    a, b = _task(11, **vars(standard)), _task(11, **vars(standard))
    try:
        a.reseed(11)
        told_a = [cap["extrinsics"] for cap, *_ in _episodes(a, 4)]
        b.reseed(11)
        b.seeds.episode_index = 3
        ((cap_b, *_),) = _episodes(b, 1)
    finally:
        a.close(), b.close()
    assert np.array_equal(told_a[3], cap_b["extrinsics"])
    assert all(np.array_equal(told_a[0], t) for t in told_a)  # one calibration per cell: the same told pose each pick
