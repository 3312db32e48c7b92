"""A scene that persists across requests (``scene.order_size``): dispensed packs leave and stay gone, the rest stays
where it fell, the next request goes to a pack still there, the scene is set up again when the order ends, and a
snapshot between two requests resumes the order exactly (the same pictures, poses and outcomes)."""

import mujoco
import numpy as np
import pytest
import torch

from pharmapick.envs.pick_env import make_env
from pharmapick.sim.cell.model import PARKED_PACKS_M
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.outcomes import FINAL_REASONS
from pharmapick.sim.scenes import _overlapping, footprints
from pharmapick.sim.state import held_tilt_deg
from pharmapick.sim.stock import CatalogueConfig, make_catalogue
from pharmapick.training.config import randomization_preset

ORDER = 6


def _env(seed=5, **overrides):
    # The tote's bellows cup, as conf/env/tote.yaml gives it: its two hinges are in the snapshot's positions.
    overrides = {"motions_per_request": 1, "bellows_deg": 25.0, **overrides}
    return make_env("tote", seed=seed, order_size=ORDER, randomization=randomization_preset("standard"), **overrides)


def _run(env, requests, td=None):
    """``requests`` oracle attempts (the requested pack's top-face centre): per request its episode, its index in the
    order, the requested slot, the outcome's reason, the packs left after it, a checksum of its picture."""
    rows = []
    for _ in range(requests):
        td = env.reset()
        task = env.task
        slot = int(td["target_slot"])
        td["action"] = torch.as_tensor(top_face_grasp(task, slot)[0], dtype=torch.float32)
        nxt = env.step(td)["next"]
        rows.append(
            (
                int(td["episode"]),
                int(td["request"]),
                slot,
                env.last_outcome["reason"],
                int(task.pick.present.sum()),
                int(td["rgb"].to(torch.int64).sum()),
                float(td["box_pose"][:, :3].double().sum()),
                nxt["order_state"].clone(),
                int(td["motion"]),
            )
        )
    return rows


@pytest.fixture(scope="module")
def order_run():
    env = _env()
    try:
        yield _run(env, ORDER + 2), env
    finally:
        env.close()


def test_an_order_picks_the_tote_down_and_a_new_one_starts(order_run):
    rows, env = order_run
    episodes = [r[0] for r in rows]
    requests = [r[1] for r in rows]
    assert episodes == list(range(ORDER + 2))
    assert requests == [*range(ORDER), 0, 1]
    left = [r[4] for r in rows]
    served = [r[3] == "success" for r in rows]
    n = env.task.scene.n_boxes
    # every dispensed pack leaves: the count of packs falls by one per success, and a new order starts full
    expected, now = [], n
    for k, ok in enumerate(served):
        now = (n if k == ORDER else now) - ok
        expected.append(now)
    assert left == expected
    assert sum(served[:ORDER]) >= ORDER - 2  # the oracle's top-face grasp serves most requests of a tote


def test_dispensed_packs_are_gone_from_the_picture_and_the_truth(order_run):
    rows, env = order_run
    task = env.task
    gone = np.flatnonzero(~task.pick.present)
    td = env.reset()
    seg = td["segmentation"].numpy()
    for slot in gone:
        assert not (seg == slot + 1).any()  # never in view
        assert int(td["box_drug"][slot]) == -1  # the truth says the slot is empty
        pos = task.mj_data.xpos[task.box_body[slot]]
        assert pos[0] == pytest.approx(PARKED_PACKS_M[0], abs=1e-6)  # parked, weightless: it has not moved
        assert pos[2] == pytest.approx(PARKED_PACKS_M[2], abs=1e-6)
    assert task.pick.present[task.target_slot]  # the request goes to a pack still there


def test_an_order_resumed_from_a_snapshot_goes_on_exactly(order_run):
    rows, _ = order_run
    cut = 3
    first = _env()
    try:
        head = _run(first, cut)
        snapshot = head[-1][7]
    finally:
        first.close()
    resumed = _env()
    try:
        resumed.task.restore_scene(snapshot.numpy())
        tail = _run(resumed, len(rows) - cut)
    finally:
        resumed.close()
    for a, b in zip(rows, head + tail, strict=True):
        assert a[:7] == b[:7] and a[8] == b[8]
        assert torch.equal(a[7], b[7])


def test_one_request_per_scene_is_the_default_and_unchanged():
    env = make_env("multi_drug", seed=2)
    try:
        rows = _run(env, 3)
    finally:
        env.close()
    assert [r[1] for r in rows] == [0, 0, 0]
    assert [r[4] for r in rows] == [4, 4, 4]  # a fresh scene every episode: nothing leaves
    assert all(float(r[7][:3].abs().sum()) == 0.0 for r in rows)  # no order continues


def test_packs_far_from_the_grasp_are_held_still_and_then_released_as_they_were():
    env = make_env("tote", seed=8, contact_radius=0.06)
    try:
        env.reset()
        task = env.task
        cm, m = task.cell_model, task.mj_model
        flags = (m.geom_contype.copy(), m.geom_conaffinity.copy(), m.body_gravcomp.copy())
        pose = top_face_grasp(task, task.target_slot)[0]
        before = task.mj_data.xpos[task.box_body].copy()
        held = cm.hold_far(pose[:2], 0.06)
        assert 0 < len(held) < task.scene.n_boxes
        assert task.target_slot not in held
        polys = footprints(before, task.pick.slot_size, cm.box_yaws())
        live = np.setdiff1d(np.arange(task.scene.n_boxes), held)
        for slot in held:  # nothing held lies on or under a pack that takes part
            assert not _overlapping(polys[slot], polys[live]).any()
        mujoco.mj_step(m, task.mj_data, nstep=50)
        after = task.mj_data.xpos[task.box_body]
        np.testing.assert_allclose(after[held], before[held], atol=1e-9)  # held: weightless, touching nothing
        cm.release_held(held)
        for now, was in zip((m.geom_contype, m.geom_conaffinity, m.body_gravcomp), flags, strict=True):
            np.testing.assert_array_equal(now, was)
    finally:
        env.close()


def test_a_pack_that_lay_askew_and_hangs_square_under_the_cup_is_held_well():
    level = np.eye(3)[None]
    lean = np.array([[[1, 0, 0], [0, np.cos(0.5), -np.sin(0.5)], [0, np.sin(0.5), np.cos(0.5)]]])  # 28.6 deg about x
    rest_up_lean = lean[:, :, 2]
    # lay leaning, hangs square: held well (the old measure said 28.6 degrees of tilt)
    assert held_tilt_deg(level, rest_up_lean)[0] == pytest.approx(0.0, abs=1e-9)
    # lay flat, swung 28.6 degrees: tilted as before
    assert held_tilt_deg(lean, np.array([[0.0, 0.0, 1.0]]))[0] == pytest.approx(np.degrees(0.5))
    # lay leaning, still leaning as it lay: held as it lay
    assert held_tilt_deg(lean, rest_up_lean)[0] == pytest.approx(0.0, abs=1e-6)


def test_packs_resting_in_the_tote_are_grounded_and_a_parked_one_is_not():
    env = make_env("tote", seed=4, order_size=3)
    try:
        env.reset()
        task = env.task
        assert task.cell_model.grounded().all()  # every pack rests on the tote's floor or on packs that do
        task.cell_model.remove_slot(0)
        mujoco.mj_forward(task.mj_model, task.mj_data)
        ground = task.cell_model.grounded()
        assert not ground[0] and ground[1:].sum() >= task.scene.n_boxes - 3  # a pack that lay on slot 0 may not
    finally:
        env.close()


def _run_offset(env, attempts, miss):
    """``attempts`` attempts, the ones in ``miss`` aimed 6 cm beside the requested pack (a sure failure): per attempt
    its request, its motion, the requested slot and the reason."""
    rows = []
    for k in range(attempts):
        td = env.reset()
        task = env.task
        slot = int(td["target_slot"])
        pose = top_face_grasp(task, slot)[0] + (np.array([0.06, 0.0, 0.0, 0.0]) if k in miss else 0.0)
        td["action"] = torch.as_tensor(pose, dtype=torch.float32)
        nxt = env.step(td)["next"]
        rows.append((int(td["request"]), int(td["motion"]), slot, env.last_outcome["reason"], nxt["order_state"]))
    return rows


def test_a_request_not_served_is_tried_again_up_to_its_motions_and_resumes_exactly():
    miss = {1, 2, 3, 5}
    env = _env(motions_per_request=3)
    try:
        rows = _run_offset(env, 8, miss)
    finally:
        env.close()
    served = [r[3] in FINAL_REASONS for r in rows]  # served, or nothing to try again
    assert not any(served[k] for k in miss)
    expected, request, motion = [], 0, 0  # the rule: a request not served is tried again, 3 attempts at most
    for ok in served:
        expected.append((request, motion))
        request, motion = (request + 1, 0) if ok or motion == 2 else (request, motion + 1)
    assert [(r[0], r[1]) for r in rows] == expected
    assert (rows[1][0], rows[2][0], rows[3][0]) == (1, 1, 1)  # attempts 1-3 miss: one request, three motions
    assert rows[4][:2] == (2, 0)  # its attempts spent, the next request comes
    # a snapshot taken with a retry pending goes on exactly
    first = _env(motions_per_request=3)
    try:
        head = _run_offset(first, 3, miss)
    finally:
        first.close()
    resumed = _env(motions_per_request=3)
    try:
        resumed.task.restore_scene(head[-1][-1].numpy())
        tail = _run_offset(resumed, 5, {k - 3 for k in miss if k >= 3})
    finally:
        resumed.close()
    assert [r[:4] for r in head + tail] == [r[:4] for r in rows]


def test_a_work_order_asks_the_tote_for_packs_that_may_be_dispensed():
    """Coded stock: every request of an order goes to an unexpired pack while the tote holds one (a warehouse system
    knows each lot's expiry and does not ask a tote for what it cannot serve)."""
    from pharmapick.training.config import compose_config, run_catalogue

    catalogue = run_catalogue(compose_config(["catalogue=generated"]))
    env = make_env("tote", seed=11, catalogue=catalogue, order_size=6, motions_per_request=1)
    try:
        expired_requests, any_expired = 0, False
        for _ in range(30):
            td = env.reset()
            task = env.task
            servable = task.stock.servable()
            any_expired |= not servable[task.pick.present].all()
            expired_requests += not servable[task.target_slot]
            td["action"] = torch.as_tensor(top_face_grasp(task, task.target_slot)[0], dtype=torch.float32)
            env.step(td)
        assert any_expired  # the totes hold expired packs ...
        assert expired_requests == 0  # ... and no request asked for one
    finally:
        env.close()


def test_a_light_pack_riding_on_the_held_one_is_a_double_pick_and_goes_back():
    """A pack lying on the requested one comes up with it; lighter than the weight check's tolerance it would leave
    with it. The interlock sees two packs under the cup and puts them back (``double_pick``): nothing is dispensed."""
    env = make_env("multi_drug", seed=3, n_boxes=2, drugs=["insulin_pen_kit", "eye_drops_5ml"], mass_tolerance_g=40.0)
    try:
        outcomes = []
        for ride in (False, True):
            env.reset()
            task = env.task
            big = task.slot_drugs.index(task.catalogue.index("insulin_pen_kit"))
            small = 1 - big
            task.pick.target_slot = big
            d, cm = task.mj_data, task.cell_model
            a, b = cm.box_qpos[big], cm.box_qpos[small]
            top = d.qpos[a + 2] + task.pick.slot_size[big, 2] / 2
            if ride:  # on the big pack's top face, towards its end, clear of the cup
                d.qpos[b : b + 7] = (d.qpos[a] + 0.042, d.qpos[a + 1], top + 0.008, 1.0, 0.0, 0.0, 0.0)
                d.qpos[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)
            task.placement.settle(60)
            out = task.execute_grasp(top_face_grasp(task, big)[0])
            outcomes.append((out["success"], out["reason"], out["interlock"]))
    finally:
        env.close()
    assert outcomes[0] == (True, "success", "passed")
    assert outcomes[1][0] is False and outcomes[1][2] == "double_pick"
    assert outcomes[1][1] in ("mispick_caught", "interlock_rejected")


def test_a_pack_the_scan_tunnel_cannot_read_leaves_for_the_exception_tray_not_dispensed(monkeypatch):
    env = _env(seed=7, motions_per_request=3, catalogue=make_catalogue(CatalogueConfig(source="generated")))
    try:
        td = env.reset()
        task = env.task
        slot = int(td["target_slot"])
        monkeypatch.setattr(task.stock, "scan_held", lambda _slot: None)  # a code no camera of the tunnel decodes
        td["action"] = torch.as_tensor(top_face_grasp(task, slot)[0], dtype=torch.float32)
        env.step(td)
        out = env.last_outcome
        assert (out["reason"], out["interlock"]) == ("interlock_rejected", "no_read")
        assert not task.pick.present[slot] and task.pick.present.sum() == task.scene.n_boxes - 1
        assert not task.pick.dispensed  # set aside, not dispensed
        monkeypatch.undo()
        td = env.reset()  # the request's next motion, on another pack of its drug
        assert int(td["motion"]) == 1 and int(td["target_slot"]) != slot
    finally:
        env.close()
