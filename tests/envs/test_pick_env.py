"""The TorchRL environment: specs, one-step episodes, outcome keys, seeding and bad options."""

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from pharmapick.envs import make_env
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.outcomes import REASON_CODE
from pharmapick.sim.randomization import RandomizationConfig
from pharmapick.training.config import compose_config
from pharmapick.training.factories import make_base_env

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


def test_the_training_config_reaches_the_task_as_its_typed_configs():
    """make_base_env hands the composed config's typed objects down: one name per value, nothing flattened."""
    cfg = compose_config(["env=tote", "catalogue=generated", "env.camera_width=128", "detector=oracle"])
    env = make_base_env(cfg, seed=0)
    try:
        task = env.task
        assert task.scene == cfg.env.scene and task.criteria is cfg.env.criteria
        assert task.cell_config.randomization is cfg.env.randomization
        assert task.cell_config.camera_above_table == 1.05 and task.sensing.width == 128
        assert task.sensing.segmentation == "geometric"  # env.segmentation=auto resolved for the oracle detector
        assert task.codes and task.pick.today == cfg.catalogue.today
    finally:
        env.close()


def test_make_env_sorts_keywords_into_the_typed_configs():
    env = make_env("single_drug", camera_above_table=0.9, min_lift=0.06, n_boxes=2, randomization={"rgb_noise": 2.0})
    try:
        task = env.task
        assert task.scene.n_boxes == 2 and task.criteria.min_lift == 0.06
        assert task.cell_config == CellConfig(camera_above_table=0.9, randomization=RandomizationConfig(rgb_noise=2.0))
    finally:
        env.close()
