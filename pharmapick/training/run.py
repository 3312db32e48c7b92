"""One training run's bookkeeping, out of the loop: provenance, the metrics logger, the MCAP episode log, the audit
log, counters and progress, checkpoints, and the shutdown of every part the run opened.

The training loop (:mod:`pharmapick.training.loop`) builds the algorithm's parts (env, agent, replay buffer,
collection, evaluation workers) and hands those that hold processes or files to :meth:`Run.closes`; everything the
run writes goes through :class:`Run`. Leaving the ``with Run(...)`` block closes the parts in :data:`SHUTDOWN_ORDER`,
on every path: a part whose close fails does not keep the next ones open.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from tqdm import tqdm

from pharmapick.agents.base import Metrics, mean_metrics
from pharmapick.training.checkpoint import load_behaviour
from pharmapick.training.collection import last_order_states
from pharmapick.training.config import TrainConfig, worker_count
from pharmapick.training.episode_records import AuditLog, batch_stats, dispense_records, eval_recorder, record_steps
from pharmapick.training.progress import RunMonitor
from pharmapick.training.resume import Counters, restore, save
from pharmapick.training.run_outputs import (
    config_yaml,
    drop_metrics_after,
    make_logger,
    make_recorder,
    write_provenance,
)

__all__ = ["SHUTDOWN_ORDER", "Run", "TrainResult"]

SHUTDOWN_ORDER = ("progress", "collection", "collector", "eval_workers", "recorder", "logger", "eval_env")
"""The order :meth:`Run.close` closes a run's parts in (those it holds): the progress bar; the collection (a batch
still being collected ends and its thread stops) before its collector (the workers and their envs); the evaluation
workers; the episode log (its last chunk and summary); the logger (flushed, a wandb run finished); the evaluation
env last, the one every other part was built from."""

P = TypeVar("P")


@dataclass
class TrainResult:
    """What a finished run reports: its best and last evaluation, and how far it got."""

    run_dir: Path
    best_success: float
    attempts: int
    updates: int
    last_eval: dict[str, float] = field(default_factory=dict)


class Run:
    """The bookkeeping of one run into ``run_dir`` (provenance written at once); use as a context manager.

    The loop calls, in order: :meth:`closes` for each part it builds, :meth:`open` once agent and buffer exist (the
    logger, a resumed checkpoint, the episode and audit logs), :meth:`begin` when start-up is over; per batch
    :meth:`collected`, :meth:`learning`, :meth:`record`, :meth:`log`, then :meth:`evaluated` or :meth:`checkpoint`
    when due; :meth:`finish` at the end."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, overrides: Sequence[str] = ()) -> None:
        self.cfg, self.dir = cfg, Path(run_dir)
        self.config_yaml = config_yaml(cfg)
        self.info = write_provenance(self.dir, self.config_yaml, list(overrides))
        self.counters = Counters()
        self.agent = self.buffer = self.catalogue = None  # the run's, from :meth:`open`
        self.logger = self.recorder = self.audit = self.monitor = None
        self.last_eval: dict[str, float] = {}
        self._closers: dict[str, Callable[[], None]] = {}
        self._logger_step = 0
        self.batches = None  # the collection's CollectedBatches (held by closes("collection", ...))
        self.behaviour_state: dict | None = None  # a resumed overlapped run's acting weights (load_behaviour)
        self._stats: dict[str, float] = {}
        self._metrics: dict[str, float] = {}

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc_info) -> bool:
        return self._shutdown().__exit__(*exc_info)  # a close's error chains onto an error in flight

    def closes(self, name: str, part: P) -> P:
        """Hold ``part`` (``name`` in :data:`SHUTDOWN_ORDER`; ``"collection"``: the
        :class:`~pharmapick.training.collection.CollectedBatches`, whose collector is shut down after it) until
        :meth:`close`; returns it."""
        if name == "collection":
            self.batches = part  # a checkpoint saves the weights its workers act with
            self._hold("collection", part.close)
            self._hold("collector", part.collector.shutdown)
        else:
            self._hold(name, part.close)
        return part

    def _hold(self, name: str, close: Callable[[], None]) -> None:
        if name not in SHUTDOWN_ORDER or name in self._closers:
            raise ValueError(f"Run holds one part of each of {SHUTDOWN_ORDER}, got another {name!r}")
        self._closers[name] = close

    def close(self) -> None:
        """Close every part held, in :data:`SHUTDOWN_ORDER`; each one even when an earlier one raised (the errors
        chain, as a ``with`` statement's do)."""
        with self._shutdown():
            pass

    def _shutdown(self) -> contextlib.ExitStack:
        """A stack whose exit closes the parts held in :data:`SHUTDOWN_ORDER` (and lets the run hold them no more)."""
        stack = contextlib.ExitStack()
        for name in reversed(SHUTDOWN_ORDER):  # the stack calls back last-in first-out
            close = self._closers.pop(name, None)
            if close is not None:
                stack.callback(close)
        return stack

    def open(self, agent, buffer, catalogue, resume_from: Path | None) -> Counters:
        """Open the logger, restore ``resume_from`` (if any) into agent, buffer and the random generators, then
        open the episode log and, for printed codes, the audit log; returns the (resumed) counters."""
        self.agent, self.buffer, self.catalogue = agent, buffer, catalogue
        self.logger = self.closes("logger", make_logger(self.cfg, self.dir))
        if resume_from is not None:
            self.counters, self._logger_step = restore(resume_from, agent, buffer, self.cfg)
            self.behaviour_state = load_behaviour(resume_from)
            print(f"[pharmapick] resumed from {resume_from} at {self.counters.attempts} attempts")
        drop_metrics_after(self.logger, self._logger_step)  # what a killed run logged past its checkpoint goes
        metadata = {"config": self.config_yaml, "seed": self.cfg.seed, "git_sha": self.info["git_sha"]}
        metadata["start_attempt"] = self.counters.attempts  # readers drop what earlier files logged from here on
        self.recorder = make_recorder(self.cfg, self.dir, metadata)
        if self.recorder is not None:
            self.closes("recorder", self.recorder)
        # printed codes: every dispense, the resumed run's from its checkpoint on
        self.audit = AuditLog(self.dir, self.counters.attempts) if catalogue.coded else None
        return self.counters

    def begin(self) -> None:
        """Start-up is over: the progress bar, and the clock of the throughput metrics, start."""
        self.monitor = self.closes("progress", RunMonitor(self.cfg.trainer, self.counters))

    def collected(self, flat) -> int:
        """Count a collected batch (flat [N]), keep its statistics for :meth:`log` and audit its dispensed packs;
        returns the index of its first episode."""
        first_episode = self.monitor.collected(flat.shape[0])
        self.counters.order_states = last_order_states(flat, worker_count(self.cfg))
        self._stats = batch_stats(flat)
        if self.audit is not None:
            step = self.counters.attempts
            self.audit.write(
                dispense_records(flat, self.catalogue, phase="train", first_episode=first_episode, step=step)
            )
        return first_episode

    def learning(self, buffer_len: int) -> bool:
        """Past the random warm-up, and the replay buffer holds a batch."""
        return self.monitor.learning(buffer_len)

    def record(self, flat, first_episode: int) -> None:
        """Write the batch's attempts into the episode log (with the critic's Q of each), timed as recording."""
        with self.monitor.recording():
            q = self.agent.q_value(flat).detach().cpu().numpy() if self.recorder is not None else None
            record_steps(
                self.recorder,
                flat,
                phase="train",
                first_episode=first_episode,
                step=self.counters.attempts,
                catalogue=self.catalogue,
                scene=self.cfg.env.scene.name,
                q_values=q,
            )

    def log(self, updates: list[Metrics]) -> None:
        """Count the batch's updates and log one value per metric at the attempt count: the batch's statistics,
        the mean of each update metric, the throughput; show them on the progress bar."""
        metrics = {**self._stats, **mean_metrics(updates)}
        self.counters.updates += len(updates)
        metrics.update(self.monitor.throughput())
        for k, v in metrics.items():
            self.logger.log_scalar(k, v, step=self.counters.attempts)
        self._logger_step = self.counters.attempts
        self.monitor.progress(metrics)
        self._metrics = metrics

    def evaluation_due(self) -> bool:
        """Every ``eval_every`` attempts and at the end (marks it done)."""
        return self.monitor.evaluation_due()

    def checkpoint_due(self) -> bool:
        """Every ``checkpoint_every`` attempts (marks it done)."""
        return self.monitor.checkpoint_due()

    def eval_recorder(self) -> Callable | None:
        """The ``on_episode`` callback that writes an evaluation's attempts into the episode log (None: no log)."""
        return eval_recorder(
            self.recorder, step=self.counters.attempts, catalogue=self.catalogue, scene=self.cfg.env.scene.name
        )

    def evaluated(self, ev: dict[str, float]) -> None:
        """Log and print an evaluation's metrics, then checkpoint as ``last`` (and ``best`` on a new best success)."""
        self.last_eval = ev
        for k, v in ev.items():
            self.logger.log_scalar(k, v, step=self.counters.attempts)
        if self.recorder is not None:
            self.recorder.record_metrics(self.counters.attempts, {**self._metrics, **ev})
        names = ["last"]
        if ev["eval/success_rate"] > self.counters.best_success:
            self.counters.best_success = ev["eval/success_rate"]
            names.append("best")
        tqdm.write(
            f"[eval @ {self.counters.attempts}] success {ev['eval/success_rate']:.3f} "
            f"[{ev['eval/success_ci95_low']:.3f}, {ev['eval/success_ci95_high']:.3f}] "
            f"mispicks {int(ev['eval/mispicks'])} (dispensed {int(ev['eval/dispensed_mispicks'])}, caught "
            f"{int(ev['eval/caught_mispicks'])}) cornell {ev['eval/cornell_accuracy']:.3f}"
            + (  # requests that may take several attempts: how many were served
                f"; requests fulfilled {ev['eval/fulfilled_rate']:.3f} of {int(ev['eval/requests'])}"
                if ev.get("eval/requests", ev["eval/episodes"]) != ev["eval/episodes"]
                else ""
            )
        )
        self.checkpoint(names)

    def checkpoint(self, names: Sequence[str] = ("last",)) -> None:
        """Save agent, replay buffer and counters as ``names`` (every save is ``last``)."""
        if self.recorder is not None:
            self.recorder.flush()  # a checkpoint implies every episode before it is on disk (resume never loses one)
        behaviour = self.batches.behaviour if self.batches is not None and self.batches.overlapped else None
        save(self.dir, self.counters, self.agent, self.buffer, self.cfg, self._logger_step, list(names), behaviour)

    def finish(self) -> TrainResult:
        """Log the throughput of the whole loop (evaluations and checkpoints included, start-up excluded) and
        return the run's result."""
        self.logger.log_scalar("time/run_attempts_per_s", self.monitor.attempts_per_s(), self._logger_step)
        c = self.counters
        return TrainResult(self.dir, float(c.best_success), c.attempts, c.updates, self.last_eval)
