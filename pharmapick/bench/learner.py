"""Learner benchmark: ms per update, and end-to-end training vs collection alone, in one run.

``run(args)`` returns:

* ``update_ms``: median wall time of one learner step of the training loop (``agent.update``: the noise step and the
  update; batch ``--batch-size``, 1 torch thread) on batches sampled from real collected transitions; ``forward_ms``
  (the loss forward, with the feature reuse the update uses) and ``backward_ms`` (backward of the summed losses) are
  measured on the same batches without stepping, so ``update_ms - forward_ms - backward_ms`` is the optimiser, target
  update and noise adaptation; ``sample_ms``: drawing the replay batch and
  :func:`~pharmapick.training.replay.learner_batch` (float32 channels-last crops and the terminal placeholder), what
  the training loop does before each update and ``update_ms`` does not include;
* ``collect_attempts_per_s``: env + perception + exploration policy alone (TorchRL collector with
  ``--workers`` workers, the policy acting from the first attempt, no updates);
* ``train_attempts_per_s``: ``python train.py`` with the default config (plus ``--workers`` and ``--attempts``) in a
  subprocess, attempts over the wall time of its training loop *including* its evaluations and checkpoints
  (``time/run_attempts_per_s``, logged once at the end; start-up is excluded), and ``ratio`` = train / collect.

The collection and the end-to-end run use the same config, so the ratio is what the learner, evaluation and
bookkeeping cost on top of collection. Figures and the machine go in the README.
"""

from __future__ import annotations

import argparse
import copy
import csv
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from pharmapick.agents import ALGOS
from pharmapick.bench import stage
from pharmapick.resources import config_dir, repository_root
from pharmapick.training.config import CollectorConfig, TrainConfig, TrainerConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "collect", "run", "time_updates"]

ROOT = repository_root()
"""The checkout whose train.py the end-to-end run starts (None for an installed package: no train.py there)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the learner benchmark's options."""
    parser.add_argument("--algo", choices=ALGOS, default="self_ddpg")
    parser.add_argument("--batch-size", **option(TrainerConfig, "batch_size"))
    count = checked(int, Allowed(ge=1))
    parser.add_argument("--updates", type=count, default=60, help="timed updates (after 10 untimed)")
    workers = option(CollectorConfig, "workers", default=2, help="collector workers for collection and training")
    parser.add_argument("--workers", **workers)
    parser.add_argument("--collect-attempts", type=count, default=480, help="timed collection attempts")
    attempts = checked(int, Allowed(ge=0))
    parser.add_argument("--attempts", type=attempts, default=2000, help="end-to-end training attempts (0: skip)")
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument("overrides", nargs="*", help="extra train.py overrides, e.g. env=clutter")


def _overrides(args: argparse.Namespace, extra: list[str]) -> list[str]:
    return [f"algo={args.algo}", f"seed={args.seed}", f"collector.workers={args.workers}", *extra]


def check(args: argparse.Namespace) -> str | None:
    """The overrides and the batch size make a valid training config (train.py's check)."""
    from pharmapick.training.command_line import check_overrides

    trained = _overrides(args, [f"trainer.total_attempts={args.attempts}"] if args.attempts > 0 else [])
    timed = [*trained, *args.overrides, f"trainer.batch_size={args.batch_size}"]  # what the timed updates use
    return check_overrides([*trained, *args.overrides], config_dir()) or check_overrides(timed, config_dir())


def _config(args: argparse.Namespace, extra: list[str]):
    from pharmapick.training.config import compose_config

    return compose_config(_overrides(args, extra))


def _median_ms(times: list[float]) -> float:
    return round(1000 * statistics.median(times), 3)


def collect(cfg, agent, attempts: int, timer=None) -> tuple[float, list]:
    """Attempts/s of the collector alone (policy acting from the start; from the end of the second batch to the end
    of the last, so worker start-up and shutdown are not counted) and the collected batches. With a
    :class:`~pharmapick.bench.parts.PartTimer`, its times are reset at the same point and its ``attempts`` and
    ``wall_s`` set to the timed span."""
    from pharmapick.training.collection import make_collector

    cfg = copy.deepcopy(cfg)
    fpb = cfg.trainer.attempts_per_batch
    cfg.trainer.warmup_attempts = 0
    cfg.trainer.total_attempts = attempts + 2 * fpb
    collector = make_collector(cfg, agent.policy)
    batches, t0, t1, n = [], None, None, 0
    try:
        for i, batch in enumerate(collector):
            batches.append(batch.reshape(-1))
            if i == 1:  # the first batches include worker start-up
                t0, n = time.perf_counter(), 0
                if timer is not None:
                    timer.reset()
            elif t0 is not None:
                n += batch.numel()
            collector.update_policy_weights_()
            t1 = time.perf_counter()  # the clock stops at the last batch: worker shutdown is not collection
    finally:
        collector.shutdown()
    if timer is not None:
        timer.attempts, timer.wall_s = n, t1 - t0
    return n / (t1 - t0), batches


def time_updates(cfg, agent, batches: list, args: argparse.Namespace) -> dict:
    from pharmapick.training.replay import learner_batch, make_replay_buffer, replay_record

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = copy.deepcopy(cfg)
            cfg.trainer.batch_size = args.batch_size
            buffer = make_replay_buffer(cfg, tmp, seed=args.seed)
            for b in batches:
                buffer.extend(replay_record(b))
            samples = [buffer.sample() for _ in range(10 + args.updates)]
            prep = []
            for _ in range(10 + args.updates):  # what the loop does before each update: sample, learner_batch
                t = time.perf_counter()
                learner_batch(buffer.sample())
                prep.append(time.perf_counter() - t)
        upd, fwd, bwd = [], [], []
        for i, raw in enumerate(samples):
            s = learner_batch(raw.clone())  # a fresh sample, as the loop hands one to the update
            t = time.perf_counter()
            agent.update(s)  # one learner step of the loop: the noise step and the update
            if i >= 10:
                upd.append(time.perf_counter() - t)
        params = [p for p in agent.loss.parameters() if p.requires_grad]
        for raw in samples[10:]:
            s = learner_batch(raw.clone())
            t = time.perf_counter()
            with agent.reused_encodings():
                out = agent.loss(s)
            t1 = time.perf_counter()
            losses = [v for k, v in out.items() if k.startswith("loss_")]
            torch.autograd.grad(sum(losses), params, allow_unused=True)
            fwd.append(t1 - t)
            bwd.append(time.perf_counter() - t1)
    finally:
        torch.set_num_threads(threads)
    return {
        "update_ms": _median_ms(upd),
        "forward_ms": _median_ms(fwd),
        "backward_ms": _median_ms(bwd),
        "sample_ms": _median_ms(prep[10:]),
    }


def _train(args: argparse.Namespace, extra: list[str]) -> float:
    """``python train.py`` end to end; attempts/s over its training loop including evaluations."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            str(ROOT / "train.py"),
            f"algo={args.algo}",
            f"seed={args.seed}",
            f"collector.workers={args.workers}",
            f"trainer.total_attempts={args.attempts}",
            "trainer.progress=false",
            f"hydra.run.dir={tmp}",
            *extra,
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=os.environ.copy())
        if proc.returncode != 0:
            raise RuntimeError(f"train.py failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
        text = next(Path(tmp).rglob("run_attempts_per_s.csv")).read_text()
        rows = list(csv.reader(text.splitlines()))
        return float(rows[-1][-1])


def run(args: argparse.Namespace) -> dict:
    """Run the benchmark and return its figures."""
    from pharmapick.training.factories import make_pick_env, make_training_agent

    if args.attempts > 0 and (ROOT is None or not (ROOT / "train.py").is_file()):
        raise SystemExit("error: the end-to-end run starts train.py from a repository checkout; --attempts 0 skips it")
    torch.manual_seed(args.seed)
    cfg = _config(args, args.overrides)
    env = make_pick_env(cfg, seed=cfg.trainer.eval_seed, selection="first", evaluation=True)
    try:
        agent = make_training_agent(cfg, env)
    finally:
        env.close()
    stage(f"collecting {args.collect_attempts} attempts with {args.workers} workers")
    collect_aps, batches = collect(cfg, agent, args.collect_attempts)
    stage(f"timing {args.updates} updates of batch {args.batch_size} on one thread")
    out = {"algo": args.algo, "batch_size": args.batch_size, "threads": 1, **time_updates(cfg, agent, batches, args)}
    out["collect_attempts_per_s"] = round(collect_aps, 2)
    out["workers"] = args.workers
    if args.attempts > 0:
        stage(f"train.py end to end: {args.attempts} attempts")
        train_aps = _train(args, args.overrides)
        out["train_attempts_per_s"] = round(train_aps, 2)
        out["ratio"] = round(train_aps / collect_aps, 3)
        out["train_attempts"] = args.attempts
    out["machine"] = f"{platform.machine()} {os.cpu_count()} cores"
    return out
