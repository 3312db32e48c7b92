"""Faults in the cell (pharmapick.sim.faults): faults=none is the cell of before bit for bit, the draws come from
(seed, episode) alone, and each fault forced on every attempt gives its reason, is noticed by the cell from its own
sensors, and never lets a wrong pack out."""

import numpy as np
import pytest
import robosuite
import torch

import pharmapick.sim.task  # noqa: F401
from pharmapick.envs.pick_env import make_env
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.faults import (
    FAULT_REASONS,
    KNOCK_DETECT_DEG,
    FaultsConfig,
    draw_faults,
    fault_mask,
    frame_problem,
    table_tilt_deg,
)
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.outcomes import REASON_CODE, REASONS
from pharmapick.training.config import compose_config, randomization_preset


def _task(scene="multi_drug", seed=3, randomization="standard", **faults):
    cell = CellConfig(randomization=randomization_preset(randomization), faults=FaultsConfig(**faults))
    return robosuite.make("PharmacyPick", robots="Gantry", scene=scene, seed=seed, cell=cell)


def _attempts(task, n):
    """n oracle attempts, each on the picture the cell accepted: (outcome, picture, faults injected, noticed)."""
    out = []
    for _ in range(n):
        task.fast_reset()
        cap = task.sensing.capture()
        o = task.execute_grasp(top_face_grasp(task)[0]) if not task.sensing.frame_verdict else {}
        task.finish_request(o)
        out.append((o, cap, set(task.faults.injected), set(task.faults.detected)))
    return out


# Outcomes and pictures of the code before faults existed (commit 0e9e966), randomization=standard, the oracle.
GOLDEN = {
    ("multi_drug", 3): [
        (144.5191199787743, 6.762062351489604, 44764.77214640379, 21745523),
        (31.213984502145617, 7.512002438894594, 45077.43913644552, 20398786),
        (28.338864418292236, 8.35117986545745, 45019.56908714771, 27102144),
    ],
    ("tote", 4): [
        (29.26455936478218, 7.418444396844009, 40031.75290888548, 25318787),
        (111.36914534290361, 6.720052663096393, 40122.550901055336, 25226149),
        (114.48262298682167, 7.035732325111674, 40072.60093182325, 25190274),
    ],
}


@pytest.mark.parametrize("scene,seed", list(GOLDEN))
def test_faults_none_is_the_cell_before_faults_bit_for_bit(scene, seed):
    none = compose_config(["faults=none"]).env.faults
    assert not none.active and FaultsConfig.from_any(vars(none)) == FaultsConfig()
    task = _task(scene, seed)
    try:
        got = _attempts(task, 3)
    finally:
        task.close()
    for (o, cap, injected, detected), (mass, force, depth_sum, rgb_sum) in zip(got, GOLDEN[(scene, seed)], strict=True):
        assert o["reason"] == "success" and not injected and not detected
        assert o["held_mass_g"] == mass and o["force"] == force  # exact: not one physics step differs
        assert float(cap["depth"].astype(np.float64).sum()) == depth_sum
        assert int(cap["rgb"].astype(np.int64).sum()) == rgb_sum


def test_draws_come_from_seed_and_episode_alone_and_one_rate_moves_no_other_draw():
    cfg = FaultsConfig(vacuum_lost=0.5, frame_dropped=0.3, camera_knocked=0.5, load_cell_drift=0.5, robot_stopped=0.5)
    a = [draw_faults(cfg, np.random.default_rng([7, e, 6])) for e in range(40)]
    b = [draw_faults(cfg, np.random.default_rng([7, e, 6])) for e in range(40)]
    assert [x.drift_g for x in a] == [x.drift_g for x in b] and [x.frames for x in a] == [x.frames for x in b]
    assert len({x.drift_g for x in a}) > 10  # episodes differ
    other = FaultsConfig(**{**vars(cfg), "robot_stopped": 0.0})
    c = [draw_faults(other, np.random.default_rng([7, e, 6])) for e in range(40)]
    assert [x.drift_g for x in a] == [x.drift_g for x in c] and all(x.stop_after_s is None for x in c)
    drifts = np.abs([x.drift_g for x in a if x.drift_g])
    assert 5.0 <= drifts.min() and drifts.max() <= 40.0
    knocks = np.degrees([np.linalg.norm(x.knock) for x in a if x.knock is not None])
    assert 0.5 <= knocks.min() and knocks.max() <= 2.0
    # the task: an episode's faults are the same whenever it is played
    t1, t2 = (
        _task(randomization="none", vacuum_lost=0.5, load_cell_drift=0.5),
        _task(randomization="none", vacuum_lost=0.5, load_cell_drift=0.5),
    )
    try:
        t1.reseed(3)  # robosuite's constructor ran a reset: start both counts at episode 0
        first = [(o.get("reason"), o.get("held_mass_g"), sorted(i)) for o, _, i, _ in _attempts(t1, 6)]
        t2.reseed(3)
        t2.seeds.episode_index = 3
        assert [(o.get("reason"), o.get("held_mass_g"), sorted(i)) for o, _, i, _ in _attempts(t2, 3)] == first[3:]
        assert any(i for *_, i in first) and any(not i for *_, i in first)
    finally:
        t1.close()
        t2.close()


def test_vacuum_lost_drops_the_pack_back_and_dispenses_nothing():
    task = _task(randomization="none", vacuum_lost=1.0)
    try:
        noticed = 0
        for o, _, injected, detected in _attempts(task, 10):
            # every attempt's vacuum failed in time; a slow leak may fail the hold before the line vacuum is down
            assert injected == {"vacuum_lost"} and not o["success"] and not o["mispick"]
            assert o["reason"] == "vacuum_lost" if detected else o["reason"] in ("weak_force", "tilted", "not_lifted")
            noticed += detected == {"vacuum_lost"}
            rise = task.mj_data.xpos[task.box_body][:, 2] - task.rest_pos[:, 2]
            assert rise.max() < task.criteria.min_lift  # it fell back onto what was below it
        assert noticed >= 9
        assert REASON_CODE["vacuum_lost"] == 16 and REASONS[16 : 16 + len(FAULT_REASONS)] == FAULT_REASONS
    finally:
        task.close()


def test_a_drifted_load_cell_is_tared_off_and_weighs_what_a_sound_one_does():
    sound, drifted = _task(randomization="none"), _task(randomization="none", load_cell_drift=1.0)
    try:
        a, b = _attempts(sound, 6), _attempts(drifted, 6)
        for (oa, *_), (ob, _, injected, detected) in zip(a, b, strict=True):
            assert injected == detected == {"load_cell_drift"}
            assert ob["reason"] == oa["reason"] == "success"
            assert abs(ob["held_mass_g"] - oa["held_mass_g"]) < 0.05  # 5-40 g of drift taken off to 0.05 g
        assert drifted.executor.cup.zero_n != 0.0 and abs(drifted.executor.cup.zero_n) > 0.04  # newtons (> 4 g)
    finally:
        sound.close()
        drifted.close()


def test_the_robot_stopping_mid_motion_ends_the_attempt_and_the_run_goes_on():
    task = _task(randomization="none", robot_stopped=1.0)
    try:
        for o, _, injected, detected in _attempts(task, 6):
            assert o["reason"] == "robot_stopped" and injected == detected == {"robot_stopped"}
        task.cell_config.faults = FaultsConfig(load_cell_drift=1e-9)  # monitors on, no stop: the robot moves again
        assert [o["reason"] for o, *_ in _attempts(task, 3)] == ["success"] * 3
    finally:
        task.close()


@pytest.mark.parametrize("fault", ["frame_dropped", "frame_frozen", "depth_dropout"])
def test_a_bad_frame_is_retaken_and_one_that_stays_bad_ends_the_attempt_without_motion(fault):
    short, long = _task(**{fault: 1.0, "frame_burst": (1, 1)}), _task(**{fault: 1.0, "frame_burst": (3, 3)})
    try:
        _attempts(short, 1)  # a frozen frame needs a frame before it
        for o, cap, injected, detected in _attempts(short, 3):
            assert o["reason"] == "success" and injected == detected == {fault}  # retaken once, picked on the retake
            assert (cap["depth"] > 0).mean() > 0.9 and cap["frame_id"] > 0
        rates = long.cell_config.faults
        long.cell_config.faults = FaultsConfig()
        _attempts(long, 1)  # one good frame first
        long.cell_config.faults = rates
        for o, _, injected, detected in _attempts(long, 2):
            assert long.sensing.frame_verdict == fault and o == {} and injected == detected == {fault}
    finally:
        short.close()
        long.close()


def test_the_env_ends_a_step_on_a_rejected_frame_with_its_reason_and_records_the_faults():
    env = make_env("multi_drug", seed=2, faults={"frame_dropped": 1.0, "frame_burst": (3, 3)}, randomization=None)
    try:
        td = env.reset()
        td["action"] = torch.as_tensor(top_face_grasp(env.task)[0], dtype=torch.float32)
        out = env.step(td)["next", "outcome"]
        assert REASONS[int(out["reason"])] == "frame_dropped" and not bool(out["success"])
        assert int(out["faults"]) == int(out["faults_injected"]) == fault_mask(["frame_dropped"]) == 2
    finally:
        env.close()


@pytest.mark.parametrize("calibration", ["truth", "estimate"])
def test_a_knocked_camera_is_noticed_from_the_table_plane_and_recalibrated(calibration):
    task = _task(seed=11, camera_knocked=1.0)
    task.cell_config.randomization.calibration = calibration
    try:
        task.reseed(11)  # robosuite's constructor ran a reset (and knocked the camera): a fresh cell
        task.fast_reset()
        knock = float(np.degrees(np.linalg.norm(task.faults.draw.knock)))
        cap = task.sensing.capture()
        assert 0.5 <= knock <= 2.0 and task.faults.detected == {"camera_knocked"}
        assert task.sensing.recalibration is not None and not task.sensing.frame_verdict
        assert task.sensing.told_error[1] < 0.3  # the new calibration, not the stale one knock degrees off
        assert table_tilt_deg(cap["depth"], cap["intrinsics"], cap["extrinsics"], task.table_z) < KNOCK_DETECT_DEG
        o = task.execute_grasp(top_face_grasp(task)[0])
        assert o["reason"] == "success"
        # the knock stays (the cell's camera is where it was knocked to); the recalibration holds: nothing to notice
        task.cell_config.faults = FaultsConfig(load_cell_drift=1e-9)  # the monitors on, no knock drawn
        task.finish_request(o)
        task.fast_reset()
        task.sensing.capture()
        assert task.faults.detected == set() and task.sensing.told_error[1] < 0.3
        assert task.sensing.knock is not None
        task.reseed(11)  # another cell (a new seed): never knocked
        assert task.sensing.knock is None and task.sensing.recalibration is None
    finally:
        task.close()


def test_a_stale_calibration_after_a_knock_is_what_the_cell_would_have_picked_on():
    """Without its check the cell would be told the camera of before the knock: the knock's angle off."""
    task = _task(seed=11, randomization="none", camera_knocked=1.0)
    try:
        task.reseed(11)
        task.fast_reset()
        knock = float(np.degrees(np.linalg.norm(task.faults.draw.knock)))
        K, T = task.sensing.renderer().intrinsics, task.sensing.renderer().extrinsics(task.mj_data)
        _, stale = task.sensing._calibrated(K, T)  # before the first picture: no recalibration yet
        from pharmapick.sim.calibration import rotation_error_deg

        assert abs(rotation_error_deg(stale[:3, :3], T[:3, :3]) - knock) < 1e-6
        cap = task.sensing.capture()
        tilt = table_tilt_deg(cap["depth"], cap["intrinsics"], stale, task.table_z)
        assert abs(tilt - knock) < 0.1  # the plane the cell fits through the stale camera tilts by the knock
    finally:
        task.close()


def test_a_sound_tote_picture_under_shifted_sensing_tilts_less_than_a_knock_and_a_turned_one_more():
    # The floor between a tote's packs shows in patches; the shifted sensor's smooth depth error tilted the largest
    # patch by up to 0.46 degrees (243 false knocks in 2,000 tote attempts). The fit now takes in the whole floor.
    from scipy.spatial.transform import Rotation

    from pharmapick.training.factories import make_base_env

    over = ["env=tote", "catalogue=generated", "catalogue.split=heldout", "randomization=shifted"]
    env = make_base_env(compose_config(over), seed=5000)
    try:
        task, sound, turned = env.task, [], []
        for _ in range(8):
            env.reset()
            cap = task.sensing.capture()
            sound.append(table_tilt_deg(cap["depth"], cap["intrinsics"], cap["extrinsics"], task.table_z))
            T = cap["extrinsics"].copy()
            T[:3, :3] = Rotation.from_euler("x", 1.0, degrees=True).as_matrix() @ T[:3, :3]
            turned.append(table_tilt_deg(cap["depth"], cap["intrinsics"], T, task.table_z))
            task.finish_request({"success": False, "reason": "target_occluded", "pose": None})
        assert max(sound) < KNOCK_DETECT_DEG < min(turned)
        assert all(abs(t - 1.0) < 0.4 for t in turned)
    finally:
        env.close()


def test_faults_options_are_checked_in_one_line():
    with pytest.raises(ValueError, match=r"unknown faults option\(s\) \['vacum_lost'\]"):
        FaultsConfig.from_any({"vacum_lost": 0.1})
    standard = compose_config(["faults=standard"]).env.faults
    assert standard.active and standard.name == "standard" and 0 < standard.vacuum_lost < 0.05


def test_a_blocked_robot_lags_as_far_as_a_stopped_one_but_pushes_so_it_is_no_stop():
    """The cup pressed 5 cm into the table: its z servo lags its command by 5 cm, as a stopped drive would, but pushes
    (a stopped drive holds where it stopped, at no effort)."""
    task = _task(randomization="none", load_cell_drift=1e-9)
    try:
        task.reseed(3)
        task.fast_reset()
        ex, d = task.executor, task.mj_data
        ex._find_servos()
        lo, hi = task.workspace_bounds()
        pos = d.xpos[task.box_body][:, :2]
        xy = next(
            p
            for p in np.random.default_rng(0).uniform(lo[:2], hi[:2], (500, 2))
            if np.linalg.norm(pos - p, axis=1).min() > 0.1
        )
        q = ex.joint_targets(np.array([xy[0], xy[1], task.table_z + 0.002, 0.0]))
        ex._set_q(q)
        d.ctrl[ex.act[2]] = q[2] - 0.05  # drive on into the table
        ex._step(3 * ex.chunk)
        lag = d.ctrl[ex.act[2]] - d.qpos[ex.joint_qpos[2]]
        assert lag < -0.03  # far behind its command: what the watchdog looks at
        assert not ex._drive_idle_behind()  # but the drive pushes: blocked, not stopped
        d.ctrl[ex.act[2]] = d.qpos[ex.joint_qpos[2]]  # a drive holding where it is ...
        ex._step(ex.chunk)
        d.ctrl[ex.act[2]] -= 0.05  # ... and a command it did not follow (no step since): it exerts nothing
        assert ex._drive_idle_behind()
    finally:
        task.close()


def test_scattered_depth_holes_pass_and_a_burst_of_dead_rows_is_a_dropout():
    # A dense tote under shifted sensing zeroes up to ~0.21 of its depth at pack edges and dark art, scattered; the
    # injected burst zeroes whole rows. Only the burst is a dropout (the whole-frame share rejected 1343 of 2,000
    # unfaulted tote pictures).
    rng = np.random.default_rng(0)
    depth = np.full((256, 256), 1.0, np.float32)
    holes = depth.copy()
    holes[rng.random(depth.shape) < 0.25] = 0.0
    assert frame_problem({"frame_id": 2, "depth": holes}, 1) == ""
    burst = depth.copy()
    burst[100:140] = 0.0  # 16% of the rows dead, 16% of the depth
    assert frame_problem({"frame_id": 2, "depth": burst}, 1) == "depth_dropout"
    assert frame_problem({"frame_id": 2, "depth": np.zeros_like(depth)}, 1) == "depth_dropout"
