"""Named seed streams: one run seed, every stream it drives distinct from every other, whatever the worker count."""

import numpy as np
import pytest
import torch

from pharmapick import seeding
from pharmapick.seeding import (
    STREAMS,
    WorkerStream,
    child_seeds,
    enter_worker,
    named_seed,
    run_streams,
    stack_seeds,
    worker_global_seeds,
)
from pharmapick.training.collection import worker_env_factories
from pharmapick.training.config import TrainConfig
from pharmapick.training.factories import agent_config


def _run_seeds(run_seed: int, workers: int) -> dict[str, int]:
    """Every seed a run with ``workers`` collection workers hands out, by what it seeds, taken from the builders:
    the worker env factories, the agent's noise config, each worker's own streams, the perception stacks (the
    evaluation env's too) and the training process's generators."""
    cfg = TrainConfig(seed=run_seed)
    cfg.collector.workers = workers
    streams = run_streams(run_seed)
    noise = agent_config(cfg).noise.seed
    seeds = {"buffer": streams.buffer, "noise": noise, "numpy": streams.numpy, "torch": run_seed}
    seeds |= dict(zip(("eval/detector", "eval/selection"), stack_seeds(cfg.trainer.eval_seed), strict=True))
    for i, factory in enumerate(worker_env_factories(cfg)):
        env = factory.args[1]
        det, sel = stack_seeds(env)
        worker = WorkerStream(run_seed, i)
        torch_seed, numpy_seed = worker_global_seeds(worker)
        seeds |= {f"env/{i}": env, f"detector/{i}": det, f"selection/{i}": sel, f"noise/{i}": worker.seed_for(noise)}
        seeds |= {f"torch/{i}": torch_seed, f"numpy/{i}": numpy_seed, f"randomization/{i}": streams.randomization(i)}
    return seeds


@pytest.mark.parametrize("run_seed", [0, 1, 12345])
def test_every_stream_is_distinct_for_1_to_64_workers(run_seed):
    for workers in (1, 2, 3, 4, 8, 16, 32, 64):
        seeds = _run_seeds(run_seed, workers)
        assert len(seeds) == 6 + 7 * workers
        assert len(set(seeds.values())) == len(seeds), workers
    # a stream's seed does not depend on how many workers there are
    assert _run_seeds(run_seed, 64)["env/3"] == _run_seeds(run_seed, 4)["env/3"]


def test_the_old_collision_is_gone():
    """child_seeds(seed, n)[i] ignores n: with 4 workers, worker 1's env seed was the replay buffer's, worker 2's
    the noise's and worker 3's numpy's (673228719 for seed 0)."""
    old = child_seeds(0, 4)
    assert old[1] == child_seeds(0, 2)[1] == 673228719
    seeds = _run_seeds(0, 4)
    assert {seeds[f"env/{i}"] for i in range(4)}.isdisjoint({seeds["buffer"], seeds["noise"], seeds["numpy"]})


def test_a_seed_the_user_gave_is_kept():
    cfg = TrainConfig()
    cfg.algo.noise.seed = 7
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


def test_entering_a_worker_seeds_its_generators_from_its_own_stream():
    state, torch_state = np.random.get_state(), torch.get_rng_state()
    try:
        draws = []
        for i in range(3):
            enter_worker(0, i)
            draws.append((np.random.randint(2**31), int(torch.randint(2**31, ()))))
        assert len({d for pair in draws for d in pair}) == 6  # per worker, and torch's apart from numpy's
        torch_seed, numpy_seed = worker_global_seeds(WorkerStream(0, 1))
        generator = torch.Generator().manual_seed(torch_seed)
        expected = (
            np.random.RandomState(numpy_seed).randint(2**31),
            int(torch.randint(2**31, (), generator=generator)),
        )
        assert draws[1] == expected  # what enter_worker(0, 1) seeded is the worker stream's seed pair
        assert seeding.worker_stream() == WorkerStream(0, 2)
    finally:
        np.random.set_state(state)
        torch.set_rng_state(torch_state)
        seeding._CURRENT = None


def test_a_worker_draws_per_episode_what_a_resumed_worker_draws():
    """begin_worker_episode: a worker's draws of episode e depend on (run seed, index, e) alone, whether it collected
    episodes 0..e-1 before (an uninterrupted run) or starts at e (a resumed one); outside a worker it does nothing."""
    from pharmapick.seeding import begin_worker_episode

    state, torch_state = np.random.get_state(), torch.get_rng_state()
    try:

        def draws(first: int, last: int) -> list[tuple]:
            enter_worker(7, 1, first)
            out = []
            for e in range(first, last):
                begin_worker_episode(e)
                out.append((e, np.random.randint(2**31), int(torch.randint(2**31, ())), seeding.worker_stream()))
                np.random.rand(e + 1), torch.rand(3 * e + 1)  # an episode's own draws, unequal in number
            return out

        straight, resumed = draws(0, 6), draws(3, 6)
        assert straight[3:] == resumed
        assert resumed[0][3].seed_for(11) == WorkerStream(7, 1, 3).seed_for(11) != WorkerStream(7, 1, 4).seed_for(11)
        assert len({d[1] for d in straight}) == 6  # each episode its own stream
        seeding._CURRENT = None
        before = torch.get_rng_state()
        begin_worker_episode(5)  # the training process: untouched
        assert torch.equal(before, torch.get_rng_state()) and seeding.worker_stream() is None
    finally:
        np.random.set_state(state)
        torch.set_rng_state(torch_state)
        seeding._CURRENT = None
