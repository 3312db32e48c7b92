"""One seed drives everything: child seeds come from numpy's SeedSequence, never seed + i.

Collection workers (TorchRL ``MultiSyncCollector`` processes, ``RayCollector`` actors) each get their own random
streams: a worker's env factory calls :func:`enter_worker` with (run seed, worker index, first episode), which seeds
that process's torch and numpy global generators (what Gaussian/OU action noise and SAC's sampling draw from) and
records the worker's :class:`WorkerStream`; noise modules with their own generator (adaptive parameter noise) read it
with :func:`worker_stream` and derive their stream from it. The training process itself never enters a stream, so a
one-worker, in-process run draws exactly what it drew before workers existed.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import torch

__all__ = [
    "STREAMS",
    "RunStreams",
    "WorkerStream",
    "begin_worker_episode",
    "child_seeds",
    "enter_worker",
    "named_seed",
    "run_streams",
    "stack_seeds",
    "stream_seed",
    "worker_global_seeds",
    "worker_stream",
]

STREAMS: dict[str, str] = {
    "env": "a collection worker's simulated scenes (index: the worker)",
    "buffer": "the replay buffer's sampling generator",
    "noise": "the exploration noise module's own generator (per worker: WorkerStream.seed_for)",
    "numpy": "the training process's global numpy generator",
    "worker": "a collection worker's global torch/numpy generators (index: the worker)",
    "detector": "a perception stack's detector error model (run seed: the stack's env seed)",
    "selection": "a perception stack's candidate selection (run seed: the stack's env seed)",
    "randomization": "domain randomization of the simulated cell (index: the worker)",
}
"""Every random stream a run draws from, by name: each is seeded from (run seed, the name, an index), so no two
streams share a seed whatever the number of workers. Evaluation scenes are not here: they are fixed by
``trainer.eval_seed`` alone, the same for every run, so runs are compared on the same scenes."""


def child_seeds(seed: int | None, n: int) -> list[int]:
    """n independent child seeds of `seed` (fresh entropy when seed is None)."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


def named_seed(run_seed: int, stream: str, index: int = 0) -> int:
    """The 32-bit seed of stream ``stream`` (one of :data:`STREAMS`) number ``index`` of run ``run_seed``."""
    if stream not in STREAMS:
        raise ValueError(f"unknown seed stream {stream!r}; valid: {', '.join(STREAMS)}")
    entropy = [int(run_seed), zlib.crc32(stream.encode()), int(index)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


@dataclass(frozen=True)
class RunStreams:
    """The named seeds of one run (see :data:`STREAMS`)."""

    run_seed: int

    def env(self, worker: int = 0) -> int:
        return named_seed(self.run_seed, "env", worker)

    @property
    def buffer(self) -> int:
        return named_seed(self.run_seed, "buffer")

    @property
    def noise(self) -> int:
        return named_seed(self.run_seed, "noise")

    @property
    def numpy(self) -> int:
        return named_seed(self.run_seed, "numpy")

    def randomization(self, worker: int = 0) -> int:
        return named_seed(self.run_seed, "randomization", worker)


def run_streams(run_seed: int) -> RunStreams:
    """The named seed streams of the run seeded ``run_seed``."""
    return RunStreams(int(run_seed))


def stack_seeds(env_seed: int | None) -> tuple[int | None, int | None]:
    """(detector, selection) seeds of a perception stack on the env seeded ``env_seed`` (None: fresh entropy)."""
    if env_seed is None:
        det, sel = child_seeds(None, 2)
        return det, sel
    return named_seed(env_seed, "detector"), named_seed(env_seed, "selection")


def stream_seed(*keys: int) -> int:
    """One 63-bit seed from a tuple of non-negative ints (numpy's SeedSequence over all of them)."""
    state = np.random.SeedSequence([int(k) for k in keys]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


@dataclass(frozen=True)
class WorkerStream:
    """A collection worker's identity and the episode it collects: the run seed, its index, and the episode
    (:func:`begin_worker_episode` moves it on at each episode, so a worker's draws are a function of the episode
    alone: a resumed worker draws what the uninterrupted one drew)."""

    run_seed: int
    index: int
    start_episode: int = 0
    """The episode these streams are of (the first one a worker collects, until its first episode begins)."""

    def seed_for(self, base_seed: int) -> int:
        """A stream of ``base_seed`` (e.g. a noise module's seed) private to this worker and episode."""
        return stream_seed(base_seed, self.index, self.start_episode)


_CURRENT: WorkerStream | None = None


def enter_worker(run_seed: int, index: int, start_episode: int = 0) -> WorkerStream:
    """Make this process collection worker ``index``: seed torch's and numpy's global generators from (run seed,
    index, start episode) and record the stream for :func:`worker_stream`. Call it in the worker process only."""
    global _CURRENT
    _CURRENT = _seeded(WorkerStream(int(run_seed), int(index), int(start_episode)))
    return _CURRENT


def begin_worker_episode(episode: int) -> None:
    """In a collection worker (nothing elsewhere), the episode about to be acted in: torch's and numpy's global
    generators, and the streams :meth:`WorkerStream.seed_for` derives (the exploration noise's), restart from (run
    seed, index, episode). What a worker draws for an episode then depends on that episode alone, not on how many
    it collected before, so a run resumed from a checkpoint draws exactly what the uninterrupted run drew."""
    global _CURRENT
    if _CURRENT is not None:
        _CURRENT = _seeded(WorkerStream(_CURRENT.run_seed, _CURRENT.index, int(episode)))


def _seeded(stream: WorkerStream) -> WorkerStream:
    torch_seed, numpy_seed = worker_global_seeds(stream)
    torch.manual_seed(torch_seed)
    np.random.seed(numpy_seed)
    return stream


def worker_global_seeds(stream: WorkerStream) -> tuple[int, int]:
    """(torch, numpy) seeds of a collection worker's global generators: the ``worker`` stream of its run seed, by
    worker index and first episode."""
    entropy = [stream.run_seed, zlib.crc32(b"worker"), stream.index, stream.start_episode]
    torch_seed, numpy_seed = np.random.SeedSequence(entropy).generate_state(2)
    return int(torch_seed), int(numpy_seed)


def worker_stream() -> WorkerStream | None:
    """The collection worker this process is (None in the training process)."""
    return _CURRENT
