"""Collection scaling: attempts/s per backend and worker count, and what the learner can consume, in one run.

``python -m pharmapick.bench collect --workers 1,2 --backend mp,ray --json [overrides]`` builds the default agent
once, then for every (backend, workers) pair times the collector alone (env + perception + exploration policy, the
policy acting from the first attempt, weights synced after every batch as train.py does, no updates; the first two
batches, which include worker start-up, are not timed). On the batches collected it times the learner step of
train.py (``learner.time_updates``), so one run gives both sides of the balance:

* ``collect[backend][workers]``: attempts/s; ``speedup[backend][workers]``: over the same backend's smallest count;
* ``learner_updates_per_s`` (1 thread) and ``learner_attempts_per_s`` = updates/s x attempts_per_batch /
  updates_per_batch: the most attempts/s the learner keeps up with at train.py's update-to-data ratio. A run is
  collection-bound below it and learner-bound above it (docs/scaling.md projects the worker count where a cluster
  saturates from these figures).
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
from types import SimpleNamespace

import torch

from pharmapick.bench.learner import collect, time_updates
from pharmapick.bench.parts import PartTimer
from pharmapick.training.config import COLLECTOR_BACKENDS, TrainConfig, TrainerConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "run"]


def _list(kind: type, allowed: Allowed):
    """An argparse type for a comma-separated list, each entry parsed and checked by :func:`checked`."""
    one = checked(kind, allowed)

    def parse(text: str) -> list:
        try:
            values = [one(t.strip()) for t in text.split(",") if t.strip()]
        except argparse.ArgumentTypeError as err:
            raise argparse.ArgumentTypeError(f"{text}: {err}") from None
        if not values:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list")
        return values

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the collection benchmark's options."""
    parser.add_argument("--workers", type=_list(int, Allowed(ge=1)), default=[1, 2], help="worker counts, e.g. 1,2")
    backends = _list(str, Allowed(choices=COLLECTOR_BACKENDS))
    # mp only unless asked: Ray is an extra (pip install -e ".[ray]") and starts a local cluster
    parser.add_argument("--backend", type=backends, default=["mp"], help="backends, e.g. mp,ray (default mp)")
    parser.add_argument("--attempts", type=checked(int, Allowed(ge=1)), default=480, help="timed attempts per pair")
    parser.add_argument("--updates", type=checked(int, Allowed(ge=1)), default=60, help="timed learner updates")
    parser.add_argument("--batch-size", **option(TrainerConfig, "batch_size"))
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parts = "also time each part of an attempt (physics, render, detection, ...) in one in-process worker"
    parser.add_argument("--parts", action="store_true", help=parts)
    parser.add_argument("overrides", nargs="*", help="extra train.py overrides, e.g. env=clutter")


def _overrides(args: argparse.Namespace, backend: str, workers: int) -> list[str]:
    return [f"seed={args.seed}", f"collector.backend={backend}", f"collector.workers={workers}", *args.overrides]


def check(args: argparse.Namespace) -> str | None:
    """Every (backend, workers) pair makes a valid training config (train.py's own check)."""
    from pharmapick.resources import config_dir
    from pharmapick.training.command_line import check_overrides

    for backend in args.backend:
        for workers in args.workers:
            problem = check_overrides(_overrides(args, backend, workers), config_dir())
            if problem is not None:
                return problem
    return None


def run(args: argparse.Namespace) -> dict:
    """Run the benchmark and return its figures."""
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_pick_env, make_training_agent

    torch.manual_seed(args.seed)
    base = compose_config(_overrides(args, "mp", 1))
    env = make_pick_env(base, seed=base.trainer.eval_seed, selection="first", evaluation=True)
    try:
        agent = make_training_agent(base, env)
    finally:
        env.close()
    rates: dict[str, dict[str, float]] = {}
    batches: list = []
    for backend in args.backend:
        for workers in args.workers:
            cfg = compose_config(_overrides(args, backend, workers))
            aps, collected = collect(cfg, agent, args.attempts)
            rates.setdefault(backend, {})[str(workers)] = round(aps, 2)
            batches = batches or collected
    least = str(min(args.workers))
    speedup = {b: {w: round(r / per[least], 3) for w, r in per.items()} for b, per in rates.items()}
    timing = time_updates(
        base, agent, batches, SimpleNamespace(batch_size=args.batch_size, updates=args.updates, seed=args.seed)
    )
    t = base.trainer
    parts = _parts(base, agent, args.attempts) if args.parts else None
    updates_per_s = 1000.0 / timing["update_ms"]
    return {
        "collect": rates,
        "speedup": speedup,
        "attempts_per_batch": t.attempts_per_batch,
        "updates_per_batch": t.updates_per_batch,
        "update_ms": timing["update_ms"],
        "learner_updates_per_s": round(updates_per_s, 1),
        "learner_attempts_per_s": round(updates_per_s * t.attempts_per_batch / t.updates_per_batch, 1),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
        **({"parts_ms_per_attempt": parts} if parts else {}),
    }


def _parts(cfg, agent, attempts: int) -> dict[str, float]:
    """ms per attempt of each part (:mod:`pharmapick.bench.parts`) in one in-process worker, and that run's rate."""
    cfg = copy.deepcopy(cfg)
    cfg.collector.workers = 1
    cfg.collector.backend = "mp"
    timer = PartTimer()
    with timer.patched({"policy": (agent.policy, "forward")}):
        aps, _ = collect(cfg, agent, attempts, timer=timer)
    out = timer.per_attempt_ms(timer.attempts, timer.wall_s)
    out["attempts_per_s_timed"] = round(aps, 2)
    return out
