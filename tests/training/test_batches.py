"""The schedule of collection and learning: which weights each batch is collected with, synchronous and overlapped.

A small stand-in for a TorchRL collector records, in every batch, the weight of the policy it acts with at the time
the batch is collected; a real collector and training run go through the same class in
``test_train_smoke.test_two_worker_runs_are_reproducible_on_both_backends``.
"""

from __future__ import annotations

import threading

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from pharmapick.training.collection import CollectedBatches, behaviour_policy


class _Collector:
    """Yields ``n`` batches; each holds the acting policy's weight when it was collected, and the collecting thread."""

    def __init__(self, acting: nn.Module, n: int, fail_at: int | None = None) -> None:
        self.acting, self.n, self.fail_at, self.syncs = acting, n, fail_at, 0

    def __iter__(self):
        for i in range(self.n):
            if i == self.fail_at:
                raise RuntimeError("worker died")
            w = self.acting.weight.detach().clone().reshape(1)
            yield TensorDict(w=w, thread=torch.tensor([threading.get_ident()]), batch_size=[1])

    def update_policy_weights_(self) -> None:
        self.syncs += 1


def _run(overlap: bool, n: int = 5) -> tuple[list[float], _Collector, set[int]]:
    policy = nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        policy.weight.fill_(0.0)
    behaviour = behaviour_policy(policy) if overlap else None
    collector = _Collector(behaviour if overlap else policy, n)
    batches = CollectedBatches(collector, policy, behaviour)
    seen, threads = [], set()
    try:
        for k, batch in enumerate(batches):
            seen.append(float(batch["w"]))
            threads.add(int(batch["thread"]))
            with torch.no_grad():
                policy.weight.fill_(k + 1.0)  # learning on batch k gives the weights k + 1
            batches.learned()
    finally:
        batches.close()
    return seen, collector, threads


def test_synchronous_batches_are_collected_with_the_weights_learned_on_every_earlier_batch():
    seen, collector, threads = _run(overlap=False)
    assert seen == [0, 1, 2, 3, 4]
    assert collector.syncs == 5 and threads == {threading.get_ident()}


def test_overlapped_batches_are_one_batch_staler_and_collected_in_a_thread():
    seen, collector, threads = _run(overlap=True)
    # Batch k + 1 is collected while the trainer learns on batch k: with the weights learned up to batch k - 1.
    assert seen == [0, 0, 1, 2, 3]
    assert collector.syncs == 5  # once before each collection after the first (and after the last batch arrives)
    assert threading.get_ident() not in threads


def test_the_workers_copy_is_not_the_trainers_policy():
    policy = nn.Linear(2, 2)
    behaviour = behaviour_policy(policy)
    assert all(a.data_ptr() != b.data_ptr() for a, b in zip(policy.parameters(), behaviour.parameters(), strict=True))
    torch.testing.assert_close(behaviour.weight, policy.weight, rtol=0, atol=0)


def test_a_collection_error_reaches_the_training_loop_and_close_ends_the_thread():
    policy = nn.Linear(1, 1, bias=False)
    behaviour = behaviour_policy(policy)
    batches = CollectedBatches(_Collector(behaviour, 5, fail_at=2), policy, behaviour)
    got = []
    with pytest.raises(RuntimeError, match="worker died"):
        for batch in batches:
            got.append(batch)
    batches.close()
    assert len(got) == 2 and batches._pool is None
