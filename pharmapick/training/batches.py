"""The collected batches train.py learns from, and when the learned weights reach the workers.

Synchronous (in-process collection, or ``collector.overlap=false``): the workers collect batch k+1 after the
trainer has learned on batch k and sent the weights (:meth:`CollectedBatches.learned`), and they wait while it
learns. Overlapped (worker processes or Ray actors, ``collector.overlap=true``): while the trainer learns on batch
k, a thread already collects batch k+1, with the weights learned up to batch k-1; the weights learned on batch k are
sent between the two collections, before batch k+2 starts. The policy the workers act with is one batch staler,
and the schedule is the same in every run, so a seeded run stays reproducible.

The workers of an overlapped run act with their own copy of the exploration policy (``behaviour``): under
``MultiSyncCollector`` the policy's parameters become the workers' shared-memory weights, and the trainer's optimiser
stepping them in place while the workers act would be a race. In-process collection is never overlapped: it would
run the policy and the learner in one process at once, drawing from the same global random stream (gaussian noise,
SAC, TD3's target smoothing), so a seeded run would no longer be reproducible.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn

__all__ = ["CollectedBatches", "behaviour_policy"]


def behaviour_policy(policy: nn.Module) -> nn.Module:
    """A copy of the exploration policy for the workers of an overlapped run (weights copied in by
    :class:`CollectedBatches`)."""
    return copy.deepcopy(policy)


class CollectedBatches:
    """Iterate the batches of ``collector``; call :meth:`learned` after learning on each one.

    ``behaviour`` None: synchronous, the collector acts with ``policy`` itself. Otherwise the collector acts with
    ``behaviour`` (see :func:`behaviour_policy`) and batches are collected one ahead, in a thread.
    """

    def __init__(self, collector, policy: nn.Module, behaviour: nn.Module | None = None) -> None:
        self.collector, self.policy, self.behaviour = collector, policy, behaviour
        self.overlapped = behaviour is not None
        self._pool: ThreadPoolExecutor | None = None
        self._pending: Future | None = None

    def __iter__(self) -> Iterator[TensorDictBase]:
        if not self.overlapped:
            yield from self.collector
            return
        it = iter(self.collector)

        def collect() -> TensorDictBase | None:
            return next(it, None)

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="pharmapick-collect")
        self._pending = self._pool.submit(collect)
        while True:
            batch, self._pending = self._pending.result(), None
            if batch is None:
                return
            batch = batch.clone()  # the next collection writes into the collector's buffers
            self._send_weights()  # what was learned so far, before the next collection starts
            self._pending = self._pool.submit(collect)
            yield batch

    def learned(self) -> None:
        """After the updates of a batch: synchronous runs send the weights now (overlapped ones send them between two
        collections)."""
        if not self.overlapped:
            self.collector.update_policy_weights_()  # the (perturbed) actor reaches every worker

    @torch.no_grad()
    def _send_weights(self) -> None:
        TensorDict.from_module(self.behaviour).update_(TensorDict.from_module(self.policy))
        self.collector.update_policy_weights_()

    def close(self) -> None:
        """Wait for a collection still running (so the collector can be shut down safely) and stop the thread."""
        if self._pending is not None:
            try:
                self._pending.result()
            except Exception:  # noqa: BLE001 - the run is ending on another error; this one would hide it
                pass
            self._pending = None
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
