"""The TorchRL environment: specs, one-step episodes, outcome keys, seeding and bad options."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from pharmapick.envs import make_env
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.outcomes import REASON_CODE

SCENES = ["single_drug", "multi_drug", "identical_pair", "clutter"]


@pytest.mark.parametrize("scene", SCENES)
def test_check_env_specs_gantry(scene):
    env = make_env(scene, "gantry", seed=0)
    try:
        check_env_specs(env)
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("scene", SCENES)
def test_check_env_specs_panda(scene):
    env = make_env(scene, "panda", seed=0)
    try:
        check_env_specs(env)
    finally:
        env.close()


def test_oracle_step_rewards_and_terminates():
    env = make_env("multi_drug", "gantry", seed=5)
    try:
        td = env.reset()
        assert td["rgb"].dtype == torch.uint8 and td["rgb"].shape == (256, 256, 3)
        assert td["depth"].shape == (256, 256, 1) and td["intrinsics"].shape == (3, 3)
        assert 0 <= int(td["target_slot"]) < 4
        assert int(td["box_drug"][int(td["target_slot"])]) == int(td["target_drug"])
        pose, _, _ = top_face_grasp(env.task)
        td["action"] = torch.tensor(pose, dtype=torch.float32)
        td = env.step(td)
        nxt = td["next"]
        assert nxt["reward"].item() == 1.0
        assert nxt["done"].item() and nxt["terminated"].item()
        assert nxt["outcome", "success"].item() and not nxt["outcome", "mispick"].item()
        assert nxt["outcome", "reason"].item() == REASON_CODE["success"]
        assert nxt["outcome", "lift_height"].item() > 0.05
    finally:
        env.close()


def test_out_of_workspace_action_is_a_failed_episode():
    env = make_env("single_drug", "gantry", seed=0)
    try:
        td = env.reset()
        td["action"] = torch.tensor([5.0, 5.0, 0.0, 0.0])
        nxt = env.step(td)["next"]
        assert nxt["reward"].item() == -1.0
        assert nxt["outcome", "reason"].item() == REASON_CODE["out_of_workspace"]
    finally:
        env.close()


def test_same_seed_same_scene_and_outcome():
    results = []
    for _ in range(2):
        env = make_env("multi_drug", "gantry", seed=11)
        torch.manual_seed(0)
        td = env.rollout(4, break_when_any_done=False)
        results.append((td["box_pose"].clone(), td["next", "reward"].clone(), td["next", "outcome", "reason"].clone()))
        env.close()
    for a, b in zip(results[0], results[1], strict=True):
        assert torch.equal(a, b)


def test_bad_options_name_the_valid_ones():
    with pytest.raises(ValueError, match="valid robots: gantry, panda"):
        make_env("multi_drug", "ur5")
    with pytest.raises(ValueError, match="valid scenes"):
        make_env("warehouse")
    with pytest.raises(ValueError, match="valid options"):
        make_env("multi_drug", camera_widht=128)
    with pytest.raises(ValueError, match="unknown drug"):
        make_env("multi_drug", drugs=["paracetamol_500", "unobtainium"], n_boxes=2)
