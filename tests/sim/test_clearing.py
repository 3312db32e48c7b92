"""The cell moves a covering pack aside (scene.move_aside): the plan, the free spot and the motion in MuJoCo."""

import numpy as np
import torch

from pharmapick.envs import make_env
from pharmapick.sim.cell.clearing import SPOT_GAP_M, free_spot
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.scenes import footprints, rects_overlap


def _pair(target: str, other: str):
    """Two packs, ``target`` requested, two motions per request and the cell's moves on."""
    scene = {"name": "pair", "n_boxes": 2, "drugs": [target, other], "target": "first", "motions_per_request": 2}
    return make_env(scene, "gantry", seed=0, move_aside=True)


def test_a_free_spot_lies_clear_of_every_pack_and_the_walls_and_none_is_found_on_a_full_floor():
    size = np.array([0.10, 0.06, 0.02])
    pos = np.array([[0.0, 0.0, 0.01], [0.15, 0.05, 0.01], [-0.2, -0.1, 0.01]])
    sizes = np.array([[0.12, 0.08, 0.02], [0.10, 0.10, 0.02], [0.08, 0.05, 0.02]])
    polys = footprints(pos, sizes, np.array([0.3, 0.0, 1.2]))
    spot = free_spot(size, polys, np.arange(3), np.zeros(2), (0.6, 0.4), away_from=pos[0])
    assert spot is not None and spot[2] in (0.0, np.pi / 2)
    mine = footprints(np.array([[spot[0], spot[1], 0.0]]), size[None], np.array([spot[2]]))[0]
    assert not any(rects_overlap(mine, p, gap=SPOT_GAP_M * 0.9) for p in polys)
    assert np.all(np.abs(mine) <= np.array([0.3, 0.2]))  # inside the tote
    assert np.linalg.norm(spot[:2]) > 0.2  # far from the pack it frees
    full = footprints(np.array([[0.0, 0.0, 0.0]]), np.array([[0.6, 0.4, 0.02]]), np.zeros(1))
    assert free_spot(size, full, np.arange(1), np.zeros(2), (0.6, 0.4), away_from=np.zeros(2)) is None


def test_a_covered_target_is_freed_by_moving_the_covering_pack_aside_and_picked_on_the_next_motion(lay_on):
    env = _pair("eye_drops_5ml", "insulin_pen_kit")
    try:
        td = env.reset()
        task = env.task
        target = task.target_slot
        lay_on(task, target, 1 - target)  # the 130 x 70 mm kit on the 50 x 30 mm eye drops
        assert task.sensing.target_occluded()
        before = task.mj_data.xpos[task.box_body[1 - target]].copy()
        td["action"] = torch.zeros(4)  # unused: the cell's own move
        nxt = env.step(td)["next"]
        out = env.last_outcome
        assert out["reason"] == "moved_aside" and out["lifted_slot"] == 1 - target
        assert float(nxt["reward"]) == -1.0 and not bool(nxt["outcome", "success"])
        assert out["sim_time"] > 0.5  # the robot moved: lift, carry, set down
        moved = task.mj_data.xpos[task.box_body[1 - target]]
        assert np.linalg.norm(moved[:2] - before[:2]) > 0.1  # the kit went elsewhere ...
        assert moved[2] - task.table_z < task.pick.slot_size[1 - target, 2]  # ... and lies on the floor
        td = env.reset()  # the request's second motion, on the tote the move left
        assert int(td["motion"]) == 1 and task.target_slot == target
        assert not task.sensing.target_occluded()
        td["action"] = torch.as_tensor(top_face_grasp(task)[0], dtype=torch.float32)
        env.step(td)
        assert env.last_outcome["reason"] == "success"
    finally:
        env.close()


def test_without_a_motion_left_a_covered_target_ends_target_occluded(lay_on):
    scene = {"name": "covered", "n_boxes": 2, "drugs": ["eye_drops_5ml", "insulin_pen_kit"], "target": "first"}
    env = make_env(scene, "gantry", seed=0, move_aside=True)  # one motion per request: nothing after a move
    try:
        td = env.reset()
        task = env.task
        lay_on(task, task.target_slot, 1 - task.target_slot)
        td["action"] = torch.zeros(4)
        env.step(td)
        assert env.last_outcome["reason"] == "target_occluded"
    finally:
        env.close()


def test_a_chosen_pack_with_a_pack_on_it_is_freed_first_and_one_with_nothing_on_it_is_picked_at_once(lay_on):
    env = _pair("insulin_pen_kit", "eye_drops_5ml")
    try:
        td = env.reset()
        task = env.task
        kit, drops = task.target_slot, 1 - task.target_slot
        lay_on(task, kit, drops)  # the eye drops on the kit: most of the kit's face still shows
        task.sensing.capture()
        assert task.sensing.pickable_slots() == [kit]
        vs, us = np.nonzero(task.sensing._faces[kit])  # a pixel of the kit's visible face (the drops sit mid-face)
        box = torch.tensor([float(us[0]), float(vs[0]), 10.0, 10.0, 0.0])
        assert task.sensing.requested_slot_at(*box[:2].tolist()) == kit
        td["action"] = torch.as_tensor(top_face_grasp(task)[0], dtype=torch.float32)
        td["target_box"] = box  # what perception chose: the kit, with a pack on it
        env.step(td)
        assert env.last_outcome["reason"] == "moved_aside" and env.last_outcome["lifted_slot"] == drops
        td = env.reset()
        assert int(td["motion"]) == 1
        task.sensing.pickable_slots()
        vs, us = np.nonzero(task.sensing._faces[kit])
        td["action"] = torch.as_tensor(top_face_grasp(task)[0], dtype=torch.float32)
        td["target_box"] = torch.tensor([float(us[0]), float(vs[0]), 10.0, 10.0, 0.0])
        env.step(td)  # nothing on it now: picked at once
        assert env.last_outcome["reason"] == "success"
    finally:
        env.close()
