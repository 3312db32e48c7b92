"""pharmapick training: ``python train.py algo=self_ddpg env=multi_drug`` (Hydra; ``--help`` lists the groups).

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

import sys
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from pharmapick.agents import mean_metrics
from pharmapick.training.cli import exit_if_invalid, exit_on, validate_or_exit
from pharmapick.training.config import TrainConfig, register_configs
from pharmapick.training.episodes import batch_stats, eval_recorder, record_steps
from pharmapick.training.eval_workers import EvalWorkers
from pharmapick.training.evaluation import evaluate
from pharmapick.training.factories import (
    BackendUnavailable,
    learner_batch,
    make_batches,
    make_eval_policy,
    make_pick_env,
    make_replay_buffer,
    make_training_agent,
    replay_record,
    seeds,
)
from pharmapick.training.metrics_log import drop_metrics_after
from pharmapick.training.monitor import RunMonitor
from pharmapick.training.provenance import write_provenance
from pharmapick.training.session import Counters, find_resume, make_logger, make_recorder, restore, save

register_configs()


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(dcfg: DictConfig) -> float:
    cfg: TrainConfig = OmegaConf.to_object(dcfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    exit_if_invalid(cfg, run_dir, (".hydra", f"{HydraConfig.get().job.name}.log"))  # before anything is written
    info = write_provenance(run_dir, dcfg, list(HydraConfig.get().overrides.task))
    torch.manual_seed(cfg.seed)
    np.random.seed(seeds(cfg.seed, 4)[3] % 2**32)
    torch.set_num_threads(cfg.trainer.threads)
    t = cfg.trainer

    # sim -> perception -> policy -> action mapping -> sim
    eval_env = make_pick_env(cfg, seed=t.eval_seed, selection="first", evaluation=True)
    agent = make_training_agent(cfg, eval_env)
    eval_policy = make_eval_policy(agent)
    buffer = make_replay_buffer(cfg, str(run_dir), seed=seeds(cfg.seed, 2)[1])
    logger = make_logger(cfg, run_dir)
    counters, logger_step = Counters(), 0
    resume_from = find_resume(cfg, run_dir)
    if resume_from is not None:
        counters, logger_step = restore(resume_from, agent, buffer, cfg)
        print(f"[pharmapick] resumed from {resume_from} at {counters.attempts} attempts")
    drop_metrics_after(logger, logger_step)  # what a killed run logged past its checkpoint (or any) is logged again
    metadata = {"config": OmegaConf.to_yaml(dcfg, resolve=True), "seed": cfg.seed, "git_sha": info["git_sha"]}
    metadata["start_attempt"] = counters.attempts  # readers drop what earlier files logged from here on (redone)
    recorder = make_recorder(cfg, run_dir, metadata)
    # Started before the collection workers, so both start up at once.
    eval_workers = EvalWorkers(cfg, agent, t.eval_workers, t.eval_seed, t.threads) if t.eval_workers else None
    try:
        with exit_on(BackendUnavailable):  # e.g. a Ray cluster that cannot be reached: one line, exit 2
            batches = make_batches(cfg, agent.policy, resume_attempts=counters.attempts)
        if eval_workers is not None:
            eval_workers.wait_ready()  # a worker that cannot start fails the run now, not at its first evaluation
    except BaseException:
        if eval_workers is not None:
            eval_workers.close()
        raise
    catalogue = eval_env.base_env.catalogue

    monitor = RunMonitor(t, counters)  # cadence, timing and the progress bar

    def checkpoint(names: list[str]) -> None:
        if recorder is not None:
            recorder.flush()  # a checkpoint implies every episode before it is on disk (resume never loses one)
        save(run_dir, counters, agent, buffer, cfg, logger_step, names)

    try:
        for batch in batches:
            flat = batch.reshape(-1)
            first_episode = monitor.collected(flat.shape[0])
            buffer.extend(replay_record(flat))  # store (s, a, r, s') in the experience pool
            metrics = batch_stats(flat)
            if monitor.learning(len(buffer)):
                steps = []
                for _ in range(t.updates_per_batch):
                    sample = learner_batch(buffer.sample())
                    # Eq. 11-12: sigma *= alpha or /= alpha, from d(mu, mu~); Eq. 7-9: critic on the TD target,
                    # actor, soft targets
                    steps.append(agent.update(sample))
                metrics.update(mean_metrics(steps))  # one float per metric per batch, averaged over its updates
                counters.updates += len(steps)
            batches.learned()  # the (perturbed) actor reaches every worker (overlapped: before their next batch)
            with monitor.recording():
                q = agent.q_value(flat).detach().numpy() if recorder is not None else None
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
                ev = result.metrics()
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
    finally:
        if eval_workers is not None:
            eval_workers.close()
        monitor.close()
        batches.close()  # a collection still running ends first
        batches.collector.shutdown()
        eval_env.close()
        logger.close()  # flushes the event file / finishes the wandb run
        if recorder is not None:
            recorder.close()
    return float(counters.best_success)


if __name__ == "__main__":
    validate_or_exit(sys.argv[1:], Path(__file__).parent / "conf")
    main()
