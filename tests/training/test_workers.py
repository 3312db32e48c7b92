"""Collection workers: each draws its own exploration noise, a seeded multi-worker run is reproducible, and the
Ray backend collects exactly what the multi-process backend collects at the same seed."""

from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick import seeding
from pharmapick.exploration.noise import NoiseConfig, make_noise
from pharmapick.exploration.param_noise import AdaptiveParameterNoise
from pharmapick.training.collection import WORKER_ONLY_KEYS, make_collector
from pharmapick.training.config import compose_config
from pharmapick.training.factories import make_pick_env, make_training_agent

SCENE_SEED = 12345


@pytest.fixture
def no_worker_stream(monkeypatch):
    """enter_worker changes process globals: restore them after the test."""
    monkeypatch.setattr(seeding, "_CURRENT", None)
    state = torch.random.get_rng_state()
    yield
    torch.random.set_rng_state(state)


def _noise() -> AdaptiveParameterNoise:
    torch.manual_seed(0)
    actor = TensorDictModule(nn.Linear(4, 2), in_keys=["observation"], out_keys=["action"])
    return make_noise(
        "adaptive_param", NoiseConfig(param_sigma_init=0.5, seed=7), actor, Bounded(-1.0, 1.0, shape=(2,))
    )


def _act(noise: AdaptiveParameterNoise) -> torch.Tensor:
    td = TensorDict({"observation": torch.ones(1, 4), "is_init": torch.ones(1, 1, dtype=torch.bool)}, [1])
    with set_exploration_type(ExplorationType.RANDOM):
        return noise(td)["action"]


def test_each_worker_draws_its_own_perturbations(no_worker_stream):
    """Copies of one noise module (what each worker process holds) diverge once they enter different worker streams,
    agree for the same stream, and act through a private copy of the perturbed actor."""
    trainer_copy = _noise()
    in_process = _act(copy.deepcopy(trainer_copy))  # no worker stream: the module's own seed
    actions = {}
    for index in (0, 1, 0):
        worker_copy = copy.deepcopy(trainer_copy)
        seeding.enter_worker(run_seed=3, index=index)
        actions.setdefault(index, []).append(_act(worker_copy))
        assert worker_copy.acting_actor is not worker_copy.perturbed_actor
        acting = dict(worker_copy.acting_actor.named_parameters())
        for name, p in worker_copy.perturbed_actor.named_parameters():
            assert acting[name].data_ptr() != p.data_ptr()
    torch.testing.assert_close(actions[0][0], actions[0][1], rtol=0, atol=0)
    assert (actions[0][0] - actions[1][0]).abs().max() > 1e-3
    assert (actions[0][0] - in_process).abs().max() > 1e-3
    # A resumed worker (a later first episode) does not replay the first run's draws.
    worker_copy = copy.deepcopy(trainer_copy)
    seeding.enter_worker(run_seed=3, index=0, start_episode=40)
    assert (_act(worker_copy) - actions[0][0]).abs().max() > 1e-3


def test_stream_seeds_differ_by_every_key():
    base = seeding.stream_seed(1, 0, 0)
    assert len({base, seeding.stream_seed(2, 0, 0), seeding.stream_seed(1, 1, 0), seeding.stream_seed(1, 0, 1)}) == 4
    assert seeding.stream_seed(1, 0, 0) == base and 0 <= base < 2**63


def _first_batch(backend: str) -> TensorDict:
    """One batch of two workers that see the same scenes (same env seed), with the policy acting from the start."""
    overrides = [
        f"collector.backend={backend}",
        "collector.workers=2",
        "trainer.total_attempts=4",
        "trainer.attempts_per_batch=4",
        "trainer.warmup_attempts=0",
        "perception.crop_size=32",
        "seed=5",
    ]
    cfg = compose_config(overrides)
    torch.manual_seed(cfg.seed)  # the networks' initial weights (train.py seeds the same way)
    env = make_pick_env(cfg, seed=1, selection="first", evaluation=True)
    agent = make_training_agent(cfg, env)
    env.close()
    collector = make_collector(cfg, agent.policy, env_seeds=[SCENE_SEED, SCENE_SEED])
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    return batch.reshape(2, -1).clone()


@pytest.mark.slow
def test_workers_explore_differently_and_backends_agree():
    """Both workers see identical scenes, so identical noise would mean identical actions (what happened before the
    workers had their own streams); the Ray actors draw exactly what the worker processes draw."""
    pytest.importorskip("ray")
    mp = _first_batch("mp")
    torch.testing.assert_close(mp["observation"][0], mp["observation"][1], rtol=0, atol=0)
    assert (mp["action"][0] - mp["action"][1]).abs().max() > 1e-2
    ray_batch = _first_batch("ray")
    torch.testing.assert_close(ray_batch["observation"], mp["observation"], rtol=0, atol=0)
    torch.testing.assert_close(ray_batch["action"], mp["action"], rtol=0, atol=0)
    # Both hand the trainer the same keys: without what only the worker reads, with what the recorder reads.
    assert set(ray_batch.keys(True, True)) == set(mp.keys(True, True))
    assert not any(k in mp.keys(True) for k in WORKER_ONLY_KEYS)
    assert {"rgb", "depth", ("next", "outcome", "reason"), ("next", "grasp_pose")} <= set(mp.keys(True, True))


def test_gaussian_and_ou_noise_draw_from_the_workers_own_global_stream(no_worker_stream):
    """torchrl's AdditiveGaussianModule and OrnsteinUhlenbeckProcessModule (and SAC's sampling) draw from torch's
    global generator, which enter_worker seeds per worker."""
    draws = {}
    for index in (0, 1, 0):
        seeding.enter_worker(run_seed=3, index=index)
        draws.setdefault(index, []).append(torch.randn(8))
    torch.testing.assert_close(draws[0][0], draws[0][1], rtol=0, atol=0)
    assert not torch.equal(draws[0][0], draws[1][0])
