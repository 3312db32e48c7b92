"""Rendered frames of the shipped policy's own cell (the simulator renders them; the planner never sees it)."""

import numpy as np
import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

FRAME_KEYS = ("rgb", "depth", "intrinsics", "extrinsics", "table_height", "target_drug")


def render_frames(config: dict, n: int, seed: int, policy=None) -> list[dict]:
    """``n`` frames (numpy arrays under the env's keys) on seeds ``seed..``; with ``policy``, each frame also holds
    the evaluation episode's chosen candidate and executed grasp pose."""
    from pharmapick.analysis.evaluate import build_config
    from pharmapick.training.eval_workers import run_episode
    from pharmapick.training.factories import make_pick_env

    env = make_pick_env(build_config({"config": config}, []), seed=seed, evaluation=True)
    frames = []
    for i in range(n):
        if policy is None:
            env.set_seed(seed + i)
            td = env.reset()
        else:
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                td = run_episode(policy, env, seed + i)
        f = {k: td.get(k).numpy() for k in FRAME_KEYS}
        f["depth"] = f["depth"][..., 0]
        f["drug"] = int(f["target_drug"][0])
        f["box_drug"] = td.get("box_drug").numpy()
        if policy is not None:
            f["candidate_index"] = int(td.get("candidate_index").reshape(-1)[0])
            f["grasp_pose"] = td.get(("next", "grasp_pose")).numpy().reshape(4)
        frames.append(f)
    env.close()
    return frames


def plan_args(f: dict) -> tuple:
    """The positional arguments of ``plan`` for a rendered frame."""
    return f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], f["drug"]


@pytest.fixture(scope="session")
def planner():
    from pharmapick.deploy import GraspPlanner

    return GraspPlanner.from_pretrained()


@pytest.fixture(scope="session")
def frames(planner) -> list[dict]:
    """12 frames with the evaluation episode's choice on each, acted by the planner's own inference policy."""
    return render_frames(planner.source.config, 12, 9_200_000, policy=planner.policy)


@pytest.fixture(scope="session")
def exported(planner, tmp_path_factory):
    """The shipped pack exported once per session."""
    from pharmapick.deploy.pack import pretrained_dir
    from pharmapick.export import export

    out = tmp_path_factory.mktemp("export")
    export(pretrained_dir(), out)
    return out


def finite(x) -> bool:
    return bool(np.isfinite(np.asarray(x, float)).all())
