"""One training run, in-process: ``train(cfg, run_dir) -> TrainResult`` (train.py is its Hydra shell).

The loop is the paper's Table 1 (self-learning DDPG with detection constraints), T = 1 attempt per episode:

    for each batch of grasp attempts:
        s  <- candidate region crops of the requested drug          (perception transforms on the sim)
        a  <- mu~(s): actor with (adaptive parameter-space) noise   (Eq. 10-12)
        r  <- +1 / -1 from the force-checked lift                   (the simulated suction pick)
        store (s, a, r, s') in the experience pool
        sample the pool: critic on the TD target (Eq. 7-8), actor by the deterministic policy gradient,
        soft target updates (Eq. 9), sigma adapted to the action-space distance
    evaluate deterministically (critic-argmax candidate), checkpoint
"""

from __future__ import annotations

import contextlib
import logging
import random
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from pharmapick.devices import resolve_device
from pharmapick.seeding import run_streams
from pharmapick.training.collection import make_batches
from pharmapick.training.config import TrainConfig
from pharmapick.training.eval_workers import EvalWorkers
from pharmapick.training.evaluation import evaluate
from pharmapick.training.factories import make_eval_policy, make_pick_env, make_training_agent
from pharmapick.training.replay import learner_batch, make_replay_buffer, replay_record
from pharmapick.training.resume import run_workers
from pharmapick.training.run import Run, TrainResult
from pharmapick.training.run_outputs import plain_library_logs
from pharmapick.training.setup_checks import learning_problem, preflight
from pharmapick.validation import require_valid

_LOG = logging.getLogger("pharmapick.train")

__all__ = ["TrainResult", "train"]


@contextlib.contextmanager
def _process_state(threads: int):
    """Leave the caller's torch thread count and global generators as they were (a test process or a notebook
    runs several trainings; each seeds the generators itself)."""
    torch_threads, torch_rng, numpy_rng = torch.get_num_threads(), torch.get_rng_state(), np.random.get_state()
    python_rng = random.getstate()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(torch_threads)
        torch.set_rng_state(torch_rng)
        np.random.set_state(numpy_rng)
        random.setstate(python_rng)


def train(cfg: TrainConfig, run_dir: str | Path, overrides: Sequence[str] = ()) -> TrainResult:
    """Train, evaluate and checkpoint into ``run_dir`` (resuming from its checkpoints/last or ``cfg.resume``).

    ``cfg`` is checked once here (:func:`~pharmapick.validation.require_valid`: schema ranges and choices, and
    what ties the groups together), then trusted by every builder; it is also what the run writes as config.yaml
    and into the MCAP metadata. ``overrides``: the command-line overrides, for the run's provenance."""
    require_valid(cfg)  # the one check of the composed config (a ConfigError names the key); builders trust it
    run_dir = Path(run_dir)
    plain_library_logs()  # no colour codes in a redirected console
    resume_from = preflight(cfg, run_dir)  # a missing package or cluster, a checkpoint that does not fit: no write
    if (problem := learning_problem(cfg)) is not None:
        _LOG.warning("this run learns nothing: %s", problem)
    cfg = run_workers(cfg, resume_from)  # ``auto`` becomes a count: the checkpoint's when resuming, else this machine's
    with _process_state(cfg.trainer.threads):
        return _train(cfg, run_dir, resume_from, overrides)


def _train(cfg: TrainConfig, run_dir: Path, resume_from: Path | None, overrides: Sequence[str]) -> TrainResult:
    """The algorithm box of the module docstring; :class:`~pharmapick.training.run.Run` keeps the books (logs,
    episode log, checkpoints) and closes what the run opened."""
    streams = run_streams(cfg.seed)
    torch.manual_seed(cfg.seed)
    np.random.seed(streams.numpy)
    t = cfg.trainer
    with Run(cfg, run_dir, overrides) as run:  # closes what it holds in its SHUTDOWN_ORDER, on every path
        # sim -> perception -> policy -> action mapping -> sim
        eval_env = run.closes("eval_env", make_pick_env(cfg, seed=t.eval_seed, selection="first", evaluation=True))
        device = resolve_device(t.device)  # the learner's; collection and evaluation episodes stay on the CPU
        agent = make_training_agent(cfg, eval_env, device)
        eval_policy = make_eval_policy(agent)
        buffer = make_replay_buffer(cfg, str(run_dir), seed=streams.buffer)
        counters = run.open(agent, buffer, eval_env.base_env.catalogue, resume_from)  # resumed: weights, pool, RNGs
        eval_workers = None  # started before the collection workers, so both start up at once
        if t.eval_workers:
            eval_workers = run.closes("eval_workers", EvalWorkers(cfg, agent, t.eval_workers, t.eval_seed, t.threads))
        # a learner off the CPU: the workers act with the same policy built on the CPU (its weights copied in)
        cpu_policy = make_training_agent(cfg, eval_env).policy if device.type != "cpu" else None
        # a resumed run's workers go on from the scenes its checkpoint left them, acting with the weights they had
        batches = make_batches(
            cfg, agent.policy, counters.attempts, cpu_policy, counters.order_states, run.behaviour_state
        )
        run.closes("collection", batches)
        if eval_workers is not None:
            eval_workers.wait_ready()  # a worker that cannot start fails the run now, not at its first evaluation
        run.begin()

        for batch in batches:  # grasp attempts: s the crops, a ~ mu~(s) (parameter noise), r from the lift
            flat = batch.reshape(-1)
            first_episode = run.collected(flat)
            buffer.extend(replay_record(flat))  # store (s, a, r, s') in the experience pool
            updates = []
            if run.learning(len(buffer)):
                for _ in range(t.updates_per_batch):
                    sample = buffer.sample()
                    if device.type != "cpu":  # off the CPU: the stored (float16) sample moves, then the placeholder
                        sample = sample.to(device)
                    sample = learner_batch(sample)
                    # the noise step, Eq. 11-12: sigma *= alpha or /= alpha from d(mu, mu~) on this sample; then
                    # Eq. 7-9: critic on the TD target, actor by the deterministic policy gradient, soft targets
                    updates.append(agent.update(sample))
            batches.learned()  # the (perturbed) actor reaches every worker (overlapped: before their next batch)
            run.record(flat, first_episode)
            run.log(updates)
            if run.evaluation_due():  # deterministic: the critic-argmax candidate on fixed scenes
                ev = evaluate(eval_policy, eval_env, t.eval_episodes, t.eval_seed, run.eval_recorder(), eval_workers)
                run.evaluated(ev.metrics())  # logged; checkpointed as last (and best)
            elif run.checkpoint_due():
                run.checkpoint()
        return run.finish()
