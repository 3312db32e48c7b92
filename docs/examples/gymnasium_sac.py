"""Stable-Baselines3's SAC on ``pharmapick/PharmacyPick-v0``, beside a random and a scripted policy.

    pip install -e ".[sb3]"
    python docs/examples/gymnasium_sac.py --attempts 1000 --eval-episodes 100

Prints one JSON object: the success rate of each policy on the same fresh evaluation scenes (the env made with the
config's ``trainer.eval_seed``, which training never sees), SAC's training attempts and wall time.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium
import numpy as np
import torch
from stable_baselines3 import SAC

import pharmapick  # noqa: F401  (registers the pharmapick/... ids)
from pharmapick.perception.regions import BOX_CHANNELS

ENV_ID = "pharmapick/PharmacyPick-v0"
DX = 4 + BOX_CHANNELS.index("box_dx")  # after RGB + height: where the detected centre is, in action units


def success_rate(policy, episodes: int, seed: int, overrides: list[str]) -> float:
    """Share of `episodes` grasp attempts that lift the requested drug, one per fresh scene of `seed`."""
    env = gymnasium.make(ENV_ID, seed=seed, overrides=overrides)
    env.action_space.seed(seed)
    wins = 0
    for _ in range(episodes):
        obs, _ = env.reset()
        _, reward, _, _, _ = env.step(policy(obs, env))
        wins += reward > 0
    env.close()
    return wins / episodes


def random_policy(obs, env):
    return env.action_space.sample()


def scripted_policy(obs, env):
    """Aim the cup at the detected box's centre: (nx, ny) = the crop's box-context channels (dx, dy)."""
    action = np.zeros(env.action_space.shape, np.float32)
    action[:2] = np.clip(obs["crop"][DX : DX + 2].mean(axis=(1, 2)), -1.0, 1.0)
    return action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=1000, help="SAC training attempts (one per episode)")
    parser.add_argument("--learning-starts", type=int, default=100, help="random attempts before SAC updates")
    parser.add_argument("--eval-episodes", type=int, default=100, help="fresh evaluation scenes per policy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("overrides", nargs="*", help="train.py overrides, e.g. perception.crop_size=32")
    args = parser.parse_args()
    torch.set_num_threads(1)

    # The few lines of the README: the registered id, SB3's SAC on its Dict observation, learn.
    env = gymnasium.make(
        ENV_ID, scene="multi_drug", robot="gantry", detector="oracle", seed=args.seed, overrides=args.overrides
    )
    start = time.perf_counter()
    model = SAC(
        "MultiInputPolicy", env, buffer_size=args.attempts, learning_starts=args.learning_starts, seed=args.seed
    )
    model.learn(total_timesteps=args.attempts)
    train_s = time.perf_counter() - start

    eval_seed = env.unwrapped.cfg.trainer.eval_seed
    env.close()
    n = args.eval_episodes
    result = {
        "env": ENV_ID,
        "eval_seed": eval_seed,
        "eval_episodes": n,
        "random": success_rate(random_policy, n, eval_seed, args.overrides),
        "scripted_centre": success_rate(scripted_policy, n, eval_seed, args.overrides),
        "sac": success_rate(lambda o, e: model.predict(o, deterministic=True)[0], n, eval_seed, args.overrides),
        "sac_attempts": args.attempts,
        "sac_train_s": round(train_s, 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
