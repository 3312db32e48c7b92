"""Named seed streams: one run seed, every stream it drives distinct from every other, whatever the worker count."""

import numpy as np
import pytest
import torch

from pharmapick import seeding
from pharmapick.seeding import STREAMS, child_seeds, enter_worker, named_seed, run_streams, stack_seeds
from pharmapick.training.collection import worker_env_factories
from pharmapick.training.config import TrainConfig
from pharmapick.training.factories import agent_config


def _run_seeds(run_seed: int, workers: int) -> dict[str, int]:
    """Every seed a run with ``workers`` collection workers hands out, by what it seeds."""
    s = run_streams(run_seed)
    seeds = {"buffer": s.buffer, "noise": s.noise, "numpy": s.numpy}
    for i in range(workers):
        env = s.env(i)
        det, sel = stack_seeds(env)
        seeds |= {f"env/{i}": env, f"detector/{i}": det, f"selection/{i}": sel}
        seeds[f"randomization/{i}"] = s.randomization(i)
    return seeds


@pytest.mark.parametrize("run_seed", [0, 1, 12345])
def test_every_stream_is_distinct_for_1_to_64_workers(run_seed):
    for workers in (1, 2, 3, 4, 8, 16, 32, 64):
        seeds = _run_seeds(run_seed, workers)
        assert len(seeds) == 3 + 4 * workers
        assert len(set(seeds.values())) == len(seeds), workers
    # a stream's seed does not depend on how many workers there are
    assert _run_seeds(run_seed, 64)["env/3"] == _run_seeds(run_seed, 4)["env/3"]


def test_the_old_collision_is_gone():
    """child_seeds(seed, n)[i] ignores n: with 4 workers, worker 1's env seed was the replay buffer's, worker 2's
    the noise's and worker 3's numpy's (673228719 for seed 0)."""
    old = child_seeds(0, 4)
    assert old[1] == child_seeds(0, 2)[1] == 673228719
    s = run_streams(0)
    assert {s.env(i) for i in range(4)}.isdisjoint({s.buffer, s.noise, s.numpy})


def test_the_run_hands_out_the_named_streams():
    cfg = TrainConfig()
    cfg.collector.workers = 4
    factories = worker_env_factories(cfg)
    assert [f.args[1] for f in factories] == [run_streams(cfg.seed).env(i) for i in range(4)]
    assert agent_config(cfg).noise.seed == run_streams(cfg.seed).noise
    cfg.algo.noise.seed = 7  # a seed the user gave is kept
    assert agent_config(cfg).noise.seed == 7


def test_named_seeds_are_fixed_numbers_and_names_are_checked():
    # Pinned: a change here changes every reproduced figure (say so in docs/results.md).
    s = run_streams(0)
    assert (s.env(0), s.env(1), s.buffer, s.noise, s.numpy) == (643454646, 73959161, 3620609649, 1230665055, 2210907391)
    assert named_seed(0, "env", 0) == named_seed(0, "env") == s.env()
    assert named_seed(0, "env", 1) != named_seed(1, "env", 0)
    with pytest.raises(ValueError, match="unknown seed stream 'replay'; valid: env, buffer"):
        named_seed(0, "replay")
    assert set(STREAMS) >= {"env", "buffer", "noise", "numpy", "worker", "detector", "selection", "randomization"}


def test_worker_global_generators_differ_per_worker_and_from_the_run_streams():
    state, torch_state = np.random.get_state(), torch.get_rng_state()
    try:
        draws = []
        for i in range(3):
            enter_worker(0, i)
            draws.append(np.random.randint(2**31))
        assert len(set(draws)) == 3
        enter_worker(0, 1)
        assert np.random.randint(2**31) == draws[1]
    finally:
        np.random.set_state(state)
        torch.set_rng_state(torch_state)
        seeding._CURRENT = None
