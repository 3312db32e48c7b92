"""One seed drives everything: child seeds come from numpy's SeedSequence, never seed + i.

Collection workers (TorchRL ``MultiSyncCollector`` processes, ``RayCollector`` actors) each get their own random
streams: a worker's env factory calls :func:`enter_worker` with (run seed, worker index, first episode), which seeds
that process's torch and numpy global generators (what Gaussian/OU action noise and SAC's sampling draw from) and
records the worker's :class:`WorkerStream`; noise modules with their own generator (adaptive parameter noise) read it
with :func:`worker_stream` and derive their stream from it. The training process itself never enters a stream, so a
one-worker, in-process run draws exactly what it drew before workers existed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["WorkerStream", "child_seeds", "enter_worker", "stream_seed", "worker_stream"]


def child_seeds(seed: int | None, n: int) -> list[int]:
    """n independent child seeds of `seed` (fresh entropy when seed is None)."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


def stream_seed(*keys: int) -> int:
    """One 63-bit seed from a tuple of non-negative ints (numpy's SeedSequence over all of them)."""
    state = np.random.SeedSequence([int(k) for k in keys]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


@dataclass(frozen=True)
class WorkerStream:
    """A collection worker's identity: the run seed, its index, and the first episode it collects (a resumed run
    continues its episodes, so its streams continue too instead of replaying the first run's)."""

    run_seed: int
    index: int
    start_episode: int = 0

    def seed_for(self, base_seed: int) -> int:
        """A stream of ``base_seed`` (e.g. a noise module's seed) private to this worker and start."""
        return stream_seed(base_seed, self.index, self.start_episode)


_CURRENT: WorkerStream | None = None


def enter_worker(run_seed: int, index: int, start_episode: int = 0) -> WorkerStream:
    """Make this process collection worker ``index``: seed torch's and numpy's global generators from (run seed,
    index, start episode) and record the stream for :func:`worker_stream`. Call it in the worker process only."""
    global _CURRENT
    stream = WorkerStream(int(run_seed), int(index), int(start_episode))
    torch_seed, numpy_seed = np.random.SeedSequence(
        [stream.run_seed, stream.index, stream.start_episode]
    ).generate_state(2)
    torch.manual_seed(int(torch_seed))
    np.random.seed(int(numpy_seed))
    _CURRENT = stream
    return stream


def worker_stream() -> WorkerStream | None:
    """The collection worker this process is (None in the training process)."""
    return _CURRENT
