"""The Gymnasium ids: registered on import, checked by gymnasium and torchrl, seeded, and the TorchRL task itself."""

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from pharmapick.gym import ENV_IDS
from pharmapick.perception.selection import apply_selection
from pharmapick.sim.outcomes import REASON_CODE, REASONS
from pharmapick.training.factories import make_pick_env

ROOT = Path(__file__).resolve().parents[2]
V0, CANDIDATES = "pharmapick/PharmacyPick-v0", "pharmapick/PharmacyPickCandidates-v0"
SMALL = ["perception.crop_size=32"]  # 8 x 16 x 16 crops: the same pipeline, a quarter of the pixels


@pytest.fixture(scope="module")
def v0():
    env = gymnasium.make(V0, seed=5, overrides=SMALL)
    yield env
    env.close()


@pytest.fixture(scope="module")
def candidates():
    env = gymnasium.make(CANDIDATES, seed=5, overrides=SMALL)
    yield env
    env.close()


def test_both_ids_are_registered_by_the_import():
    assert set(ENV_IDS) == {V0, CANDIDATES} and all(i in gymnasium.registry for i in ENV_IDS)


@pytest.mark.slow
def test_the_module_prefix_makes_it_without_an_import():
    probe = (
        "import sys, gymnasium; "
        f"env = gymnasium.make('pharmapick:{V0}', overrides={SMALL!r}); "
        "obs, info = env.reset(seed=1); "
        "print(sorted(obs), info['drug'] != '', 'pharmapick' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "['candidate_box', 'crop', 'perception_ok', 'target_drug'] True True"


def test_spaces(v0, candidates):
    assert v0.action_space == gymnasium.spaces.Box(-1.0, 1.0, (6,), np.float32)
    obs = v0.observation_space
    assert obs["crop"].shape == (8, 16, 16) and obs["candidate_box"].shape == (5,)
    assert obs["target_drug"].n == 10 and obs["perception_ok"].n == 1
    act = candidates.action_space
    assert act["candidate"].n == 32 and act["grasp"] == v0.action_space
    obs = candidates.observation_space
    assert obs["candidates"].shape == (32, 8, 16, 16) and obs["candidate_mask"].n == 32


@pytest.mark.parametrize("env_id", [V0, pytest.param(CANDIDATES, marks=pytest.mark.slow)])
def test_gymnasium_check_env_passes(env_id, request):
    env = request.getfixturevalue("v0" if env_id == V0 else "candidates").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # The crops (metres, action units) and boxes (pixels) are unbounded, as in the TorchRL specs; nothing else warns.
    assert {str(w.message) for w in caught} <= {
        "\x1b[33mWARN: A Box observation space minimum value is -infinity. This is probably too low.\x1b[0m",
        "\x1b[33mWARN: A Box observation space maximum value is infinity. This is probably too high.\x1b[0m",
    }


def test_seeded_reset_restarts_the_seeds_sequence(v0):
    first, info = v0.reset(seed=11)
    v0.step(v0.action_space.sample())
    second, info2 = v0.reset()
    assert info["episode"] == 0 and info2["episode"] == 1
    assert not np.array_equal(first["crop"], second["crop"])
    again, info3 = v0.reset(seed=11)
    assert info3 == info
    assert all(np.array_equal(first[k], again[k]) for k in first)
    other, _ = v0.reset(seed=12)
    assert not np.array_equal(first["crop"], other["crop"])


def test_random_rollout_of_50_attempts(v0):
    v0.action_space.seed(0)
    v0.reset(seed=3)
    outcomes = []
    for attempt in range(50):
        if attempt:
            v0.reset()
        obs, reward, terminated, truncated, info = v0.step(v0.action_space.sample())
        assert terminated and not truncated  # one grasp attempt per episode
        outcomes.append((reward, info))
    assert [info["episode"] for _, info in outcomes] == list(range(50))
    assert all(reward == (1.0 if info["success"] else -1.0) for reward, info in outcomes)
    assert all(info["reason"] in REASONS and info["grasp_pose"].shape == (4,) for _, info in outcomes)
    assert all(info["reason"] == "success" for _, info in outcomes if info["success"])
    assert all(not info["success"] for _, info in outcomes if info["mispick"])
    wins = sum(info["success"] for _, info in outcomes)
    assert 5 <= wins <= 35  # random actions inside the chosen candidate: neither never nor always


def _same_attempts(env, task, episodes: int, act_in_task) -> None:
    """Episode by episode: the gymnasium env and the TorchRL stack show the same scene and produce the same outcome."""
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        obs, info = env.reset() if _ else env.reset(seed=env.unwrapped.cfg.seed)
        td = task.reset()
        assert np.array_equal(env.render(), td["rgb"].numpy())  # the same scene
        assert info["episode"] == int(td["episode"])
        grasp = rng.uniform(-1, 1, 6).astype(np.float32)
        index = int(rng.integers(max(info["candidates"], 1)))
        _, reward, _, _, step_info = env.step({"candidate": index, "grasp": grasp} if "candidates" in obs else grasp)
        nxt = act_in_task(td, obs, index, grasp)
        assert reward == float(nxt["reward"])
        assert REASON_CODE[step_info["reason"]] == int(nxt["outcome", "reason"])
        assert np.array_equal(step_info["grasp_pose"], nxt["grasp_pose"].numpy())
        assert step_info["mispick"] == bool(nxt["outcome", "mispick"])


def test_v0_is_the_torchrl_task():
    env = gymnasium.make(V0, seed=21, overrides=SMALL, render_mode="rgb_array")
    task = make_pick_env(env.unwrapped.cfg, seed=21)  # what a training worker runs with seed 21

    def act(td, obs, index, grasp):
        assert np.array_equal(obs["crop"], td["observation"].numpy())
        assert np.array_equal(obs["candidate_box"], td["candidate_box"].numpy())
        td["action"] = torch.from_numpy(grasp)
        return task.step(td)["next"]

    try:
        _same_attempts(env, task, 3, act)
        task.close()
        task = make_pick_env(env.unwrapped.cfg, seed=21)
        _same_attempts(env, task, 2, act)  # reset(seed=21) after 3 episodes of seed 21: the sequence restarts
        env.reset(seed=22)
        env.step(env.action_space.sample())
        task.close()
        task = make_pick_env(env.unwrapped.cfg, seed=21)
        _same_attempts(env, task, 2, act)  # back from another seed (the stack is rebuilt): a fresh env again
    finally:
        task.close()
        env.close()


def test_candidates_variant_is_the_torchrl_evaluation_task():
    env = gymnasium.make(CANDIDATES, seed=21, overrides=SMALL, render_mode="rgb_array")
    task = make_pick_env(env.unwrapped.cfg, seed=21, evaluation=True)  # the evaluation env: every candidate kept

    def act(td, obs, index, grasp):
        assert np.array_equal(obs["candidates"], td["candidates"].numpy())
        assert np.array_equal(obs["candidate_mask"], td["candidate_mask"].numpy().astype(np.int8))
        td = apply_selection(td, torch.tensor([index]))
        td["action"] = torch.from_numpy(grasp)
        return task.step(td)["next"]

    try:
        _same_attempts(env, task, 6, act)
    finally:
        task.close()
        env.close()


@pytest.mark.parametrize("env_id", [V0, CANDIDATES])
def test_torchrl_gymenv_wraps_the_id(env_id):
    env = GymEnv(env_id, seed=2, overrides=SMALL)
    try:
        check_env_specs(env, seed=0)
        rollout = env.rollout(4, break_when_any_done=False)
        assert rollout["next", "done"].all() and set(rollout["next", "reward"].unique().tolist()) <= {-1.0, 1.0}
    finally:
        env.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scene": "pharmacy"}, "scene='pharmacy': unknown option; valid: clutter, identical_pair, multi_drug, "),
        ({"robot": "ur5"}, "robot='ur5': unknown option; valid: gantry, panda"),
        ({"detector": "yolo"}, "detector='yolo': unknown option; valid: depth, learned, oracle"),
        ({"seed": "zero"}, "seed='zero': expected an integer"),
        ({"overrides": ["perception.crop_size=big"]}, "Value 'big' of type 'str' could not be converted to Integer"),
        ({"env": "clutter"}, "got an unexpected keyword argument 'env'; valid: scene, robot, detector, seed, "),
    ],
)
def test_a_wrong_choice_is_a_one_line_error(kwargs, message):
    with pytest.raises((ValueError, TypeError)) as err:
        gymnasium.make(V0, **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_scene_robot_detector_choose_the_torchrl_config():
    env = gymnasium.make(V0, scene="clutter", detector="depth", seed=4, overrides=SMALL)
    try:
        cfg = env.unwrapped.cfg
        assert (cfg.env.scene.name, cfg.robot.name, cfg.perception.detector.name, cfg.seed) == (
            "clutter",
            "gantry",
            "depth",
            4,
        )
        assert env.unwrapped.torchrl_env.base_env.task.scene.n_boxes == 9
        obs, info = env.reset()
        assert obs["crop"].shape == (8, 16, 16) and info["episode"] == 0
    finally:
        env.close()
