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
import copy
import random
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from pharmapick.agents import mean_metrics
from pharmapick.devices import resolve_device
from pharmapick.seeding import run_streams
from pharmapick.training import checkpoint as ckpt
from pharmapick.training.collection import make_batches
from pharmapick.training.config import TrainConfig, worker_count
from pharmapick.training.episode_records import AuditLog, batch_stats, dispense_records, eval_recorder, record_steps
from pharmapick.training.eval_workers import EvalWorkers
from pharmapick.training.evaluation import evaluate
from pharmapick.training.factories import make_eval_policy, make_pick_env, make_training_agent
from pharmapick.training.progress import RunMonitor
from pharmapick.training.replay import learner_batch, make_replay_buffer, replay_record
from pharmapick.training.resume import Counters, restore, save
from pharmapick.training.run_outputs import drop_metrics_after, make_logger, make_recorder, write_provenance
from pharmapick.training.setup_checks import preflight
from pharmapick.validation import require_valid

__all__ = ["TrainResult", "train"]


@dataclass
class TrainResult:
    """What a finished run reports: its best and last evaluation, and how far it got."""

    run_dir: Path
    best_success: float
    attempts: int
    updates: int
    last_eval: dict[str, float] = field(default_factory=dict)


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


def train(
    cfg: TrainConfig, run_dir: str | Path, config: DictConfig | None = None, overrides: Sequence[str] = ()
) -> TrainResult:
    """Train, evaluate and checkpoint into ``run_dir`` (resuming from its checkpoints/last or ``cfg.resume``).

    ``cfg`` is checked once here (:func:`~pharmapick.validation.require_valid`: schema ranges and choices, and
    what ties the groups together), then trusted by every builder; ``config`` is the
    composed DictConfig it came from (written as config.yaml and into the MCAP metadata; default: ``cfg`` itself)
    and ``overrides`` the command-line overrides, for the run's provenance."""
    require_valid(cfg)  # the one check of the composed config (a ConfigError names the key); builders trust it
    run_dir = Path(run_dir)
    resume_from = preflight(cfg, run_dir)  # a missing package or cluster, a checkpoint that does not fit: no write
    dcfg = copy.deepcopy(config) if config is not None else OmegaConf.structured(cfg)
    # ``auto`` becomes a count (in config.yaml too): the checkpoint's when resuming, else this machine's
    workers = _resumed_workers(resume_from) if cfg.collector.workers == "auto" and resume_from else None
    cfg = replace(cfg, collector=replace(cfg.collector, workers=workers or worker_count(cfg)))
    OmegaConf.update(dcfg, "collector.workers", cfg.collector.workers, force_add=True)
    info = write_provenance(run_dir, dcfg, list(overrides))
    with _process_state(cfg.trainer.threads):
        return _train(cfg, run_dir, dcfg, info, resume_from)


def _resumed_workers(checkpoint: Path) -> int | None:
    """The worker count the checkpoint's run collected with (a number since ``auto`` resolves at the start; None for
    a checkpoint that does not record one): a resumed ``auto`` run keeps its streams whatever machine it moved to."""
    workers = ckpt.read_meta(checkpoint).get("config", {}).get("collector", {}).get("workers")
    return workers if isinstance(workers, int) and not isinstance(workers, bool) and workers >= 1 else None


def _train(cfg: TrainConfig, run_dir: Path, dcfg: DictConfig, info: dict, resume_from: Path | None) -> TrainResult:
    streams = run_streams(cfg.seed)
    torch.manual_seed(cfg.seed)
    np.random.seed(streams.numpy)
    t = cfg.trainer
    with contextlib.ExitStack() as cleanup:  # one scope: what is built is closed in reverse order, on every path
        # sim -> perception -> policy -> action mapping -> sim
        eval_env = make_pick_env(cfg, seed=t.eval_seed, selection="first", evaluation=True)
        cleanup.callback(eval_env.close)
        device = resolve_device(t.device)  # the learner's; collection and evaluation episodes stay on the CPU
        agent = make_training_agent(cfg, eval_env, device)
        eval_policy = make_eval_policy(agent)
        buffer = make_replay_buffer(cfg, str(run_dir), seed=streams.buffer)
        logger = make_logger(cfg, run_dir)
        cleanup.callback(logger.close)  # flushes the event file / finishes the wandb run
        counters, logger_step = Counters(), 0
        if resume_from is not None:
            counters, logger_step = restore(resume_from, agent, buffer, cfg)
            print(f"[pharmapick] resumed from {resume_from} at {counters.attempts} attempts")
        drop_metrics_after(logger, logger_step)  # what a killed run logged past its checkpoint is logged again
        metadata = {"config": OmegaConf.to_yaml(dcfg, resolve=True), "seed": cfg.seed, "git_sha": info["git_sha"]}
        metadata["start_attempt"] = counters.attempts  # readers drop what earlier files logged from here on
        recorder = make_recorder(cfg, run_dir, metadata)
        if recorder is not None:
            cleanup.callback(recorder.close)
        # Started before the collection workers, so both start up at once; closed first (also below).
        eval_workers = EvalWorkers(cfg, agent, t.eval_workers, t.eval_seed, t.threads) if t.eval_workers else None
        if eval_workers is not None:
            cleanup.callback(eval_workers.close)
        # a learner off the CPU: the workers act with the same policy built on the CPU (its weights copied in)
        cpu_policy = make_training_agent(cfg, eval_env).policy if device.type != "cpu" else None
        batches = make_batches(cfg, agent.policy, resume_attempts=counters.attempts, cpu_policy=cpu_policy)
        cleanup.callback(batches.collector.shutdown)
        cleanup.callback(batches.close)  # a collection still running ends first
        if eval_workers is not None:
            cleanup.callback(eval_workers.close)
            eval_workers.wait_ready()  # a worker that cannot start fails the run now, not at its first evaluation
        catalogue = eval_env.base_env.catalogue
        audit = AuditLog(run_dir, counters.attempts) if catalogue.coded else None  # printed codes: every dispense
        monitor = RunMonitor(t, counters)  # cadence, timing and the progress bar
        cleanup.callback(monitor.close)
        last_eval: dict[str, float] = {}

        def checkpoint(names: list[str]) -> None:
            if recorder is not None:
                recorder.flush()  # a checkpoint implies every episode before it is on disk (resume never loses one)
            save(run_dir, counters, agent, buffer, cfg, logger_step, names)

        for batch in batches:
            flat = batch.reshape(-1)
            first_episode = monitor.collected(flat.shape[0])
            buffer.extend(replay_record(flat))  # store (s, a, r, s') in the experience pool
            metrics = batch_stats(flat)
            if audit is not None:
                step = counters.attempts
                audit.write(dispense_records(flat, catalogue, phase="train", first_episode=first_episode, step=step))
            if monitor.learning(len(buffer)):
                steps = []
                for _ in range(t.updates_per_batch):
                    sample = buffer.sample()
                    if device.type != "cpu":  # off the CPU: the stored (float16) sample moves, then the placeholder
                        sample = sample.to(device)
                    sample = learner_batch(sample)
                    # Eq. 11-12: sigma *= alpha or /= alpha from d(mu, mu~), then Eq. 7-9: critic on the TD
                    # target, actor, soft targets
                    steps.append(agent.update(sample))
                metrics.update(mean_metrics(steps))  # one float per metric per batch, averaged over its updates
                counters.updates += len(steps)
            batches.learned()  # the (perturbed) actor reaches every worker (overlapped: before their next batch)
            with monitor.recording():
                q = agent.q_value(flat).detach().cpu().numpy() if recorder is not None else None
                record_steps(
                    recorder,
                    flat,
                    phase="train",
                    first_episode=first_episode,
                    step=counters.attempts,
                    catalogue=catalogue,
                    scene=cfg.env.scene.name,
                    q_values=q,
                )
            metrics.update(monitor.throughput())
            for k, v in metrics.items():
                logger.log_scalar(k, v, step=counters.attempts)
            logger_step = counters.attempts
            monitor.progress(metrics)
            if monitor.evaluation_due():
                record = eval_recorder(recorder, step=counters.attempts, catalogue=catalogue, scene=cfg.env.scene.name)
                result = evaluate(eval_policy, eval_env, t.eval_episodes, t.eval_seed, record, eval_workers)
                last_eval = ev = result.metrics()
                for k, v in ev.items():
                    logger.log_scalar(k, v, step=counters.attempts)
                if recorder is not None:
                    recorder.record_metrics(counters.attempts, {**metrics, **ev})
                names = ["last"]
                if ev["eval/success_rate"] > counters.best_success:
                    counters.best_success = ev["eval/success_rate"]
                    names.append("best")
                tqdm.write(
                    f"[eval @ {counters.attempts}] success {ev['eval/success_rate']:.3f} "
                    f"[{ev['eval/success_ci95_low']:.3f}, {ev['eval/success_ci95_high']:.3f}] "
                    f"mispicks {int(ev['eval/mispicks'])} (dispensed {int(ev['eval/dispensed_mispicks'])}, caught "
                    f"{int(ev['eval/caught_mispicks'])}) cornell {ev['eval/cornell_accuracy']:.3f}"
                )
                checkpoint(names)
            elif monitor.checkpoint_due():
                checkpoint(["last"])
        # Throughput of the whole loop, evaluations and checkpoints included (start-up excluded).
        logger.log_scalar("time/run_attempts_per_s", monitor.attempts_per_s(), logger_step)
    return TrainResult(run_dir, float(counters.best_success), counters.attempts, counters.updates, last_eval)
