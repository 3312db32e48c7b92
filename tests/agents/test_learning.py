"""self_ddpg learns a contextual bandit shaped like the real task (one-step episodes, crops, +/-1 reward).

Scene: a 4x32x32 crop (dim RGB + depth) with a bright, raised 5x5 square; the best (nx, ny) is the square's
centre in [-1, 1]. Reward +1 if ||(nx, ny) - centre|| < 0.3, else -1 (a random policy hits ~7-10%).
Seed 0, 250 iterations of 16 attempts + 1 update of 64: deterministic success on 256 fixed eval scenes must
reach >= 0.5 (observed ~0.7-0.9; starts at ~0.1). About 15-20 s on 2 CPU cores.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.agents import NetworkConfig, algo_config, make_agent

S, RADIUS, SEED, ITERS, N_ENV, THRESHOLD = 32, 0.3, 0, 250, 16, 0.5


def _scenes(n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    centre = torch.rand(n, 2, generator=g) * 1.6 - 0.8
    obs = torch.zeros(n, 4, S, S)
    obs[:, :3] = 0.2 * torch.rand(n, 3, 1, 1, generator=g)
    px = ((centre + 1) / 2 * (S - 1)).round().long()  # nx -> column, ny -> row
    for i in range(n):
        c, r = px[i].tolist()
        obs[i, :3, max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = 1.0
        obs[i, 3, max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3] = 0.03  # 3 cm above the table
    return obs, centre


def _reward(action: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    hit = (action[:, :2] - centre).norm(dim=-1) < RADIUS
    return torch.where(hit, 1.0, -1.0).unsqueeze(-1)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:No target network updater")
def test_self_ddpg_learns_bandit():
    torch.manual_seed(SEED)
    g = torch.Generator().manual_seed(SEED)
    cfg = algo_config("self_ddpg", network=NetworkConfig(conv_channels=(8, 16)))
    # sigma_init 0.1 perturbs Xavier weights of width-256 layers by ~2x their scale (d ~ 1); starting lower
    # lets the adaptation reach d ~ delta within the short run instead of ~250 updates of /1.01.
    cfg.noise.param_sigma_init = 0.05
    cfg.noise.seed = SEED
    agent = make_agent(cfg, Composite(observation=Unbounded(shape=(4, S, S))), Bounded(-1, 1, (6,)))
    rb = ReplayBuffer(storage=LazyTensorStorage(ITERS * N_ENV), batch_size=64)
    eval_obs, eval_centre = _scenes(256, torch.Generator().manual_seed(1234))

    def success() -> float:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            a = agent.actor(TensorDict(observation=eval_obs, batch_size=[256]))["action"]
        return float((_reward(a, eval_centre) > 0).float().mean())

    initial = success()
    done = torch.ones(N_ENV, 1, dtype=torch.bool)
    for _ in range(ITERS):
        obs, centre = _scenes(N_ENV, g)
        td = TensorDict(observation=obs, is_init=done.clone(), batch_size=[N_ENV])
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            td = agent.policy(td)
        td["next"] = TensorDict(
            observation=obs,
            reward=_reward(td["action"], centre),
            done=done,
            terminated=done,
            batch_size=[N_ENV],
        )
        rb.extend(td.exclude("is_init"))
        if len(rb) >= 64:
            sample = rb.sample()
            metrics = agent.update(sample)
    final = success()
    print(f"success {initial:.2f} -> {final:.2f}")
    assert initial < 0.2
    assert final >= THRESHOLD, f"success {initial:.2f} -> {final:.2f}"
    assert 1e-3 <= metrics["train/sigma"] <= 1.0 and metrics["train/param_noise_distance"] > 0
