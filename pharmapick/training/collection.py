"""Collection: the collection workers' envs, TorchRL's collectors (in-process, worker processes, Ray actors) and the
batches the training loop learns from, with when the learned weights reach the workers.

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
from functools import partial

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType

from pharmapick.seeding import enter_worker, run_streams
from pharmapick.training.config import TrainConfig, worker_count
from pharmapick.training.factories import make_pick_env

__all__ = [
    "BackendUnavailable",
    "CollectedBatches",
    "WORKER_ONLY_KEYS",
    "behaviour_policy",
    "copy_weights",
    "last_order_states",
    "make_batches",
    "make_collector",
    "trainer_view",
    "worker_env_factories",
]


def behaviour_policy(policy: nn.Module) -> nn.Module:
    """A copy of the exploration policy for the workers of an overlapped run (weights copied in by
    :class:`CollectedBatches`)."""
    return copy.deepcopy(policy)


@torch.no_grad()
def copy_weights(into: nn.Module, source: nn.Module) -> None:
    """``source``'s parameters and buffers into ``into`` (the same policy built twice; across devices too)."""
    TensorDict.from_module(into).update_(TensorDict.from_module(source))


class CollectedBatches:
    """Iterate the batches of ``collector``; call :meth:`learned` after learning on each one.

    ``behaviour`` None: the collector acts with ``policy`` itself. Otherwise the collector acts with ``behaviour``
    (see :func:`behaviour_policy`), which receives ``policy``'s weights before each collection; ``overlapped``:
    batches are collected one ahead, in a thread.
    """

    def __init__(
        self, collector, policy: nn.Module, behaviour: nn.Module | None = None, overlapped: bool | None = None
    ) -> None:
        self.collector, self.policy, self.behaviour = collector, policy, behaviour
        self.overlapped = behaviour is not None if overlapped is None else overlapped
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
        if self.overlapped:
            return
        if self.behaviour is not None:  # a learner on another device: its weights into the workers' CPU copy
            self._send_weights()
        else:
            self.collector.update_policy_weights_()  # the (perturbed) actor reaches every worker

    def _send_weights(self) -> None:
        copy_weights(self.behaviour, self.policy)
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


WORKER_ONLY_KEYS = [
    "segmentation",  # read by the oracle detector in the worker; int64, 0.5 MB per attempt
    "target_face",  # read by the action mapping in the worker
    *(("next", k) for k in ("rgb", "depth", "segmentation", "target_face")),  # the terminal frame: never read
]
"""Keys of a collected step that the training process never reads (the recorder reads the root ``rgb`` and
``depth``); 1.6 of the 2.2 MB per attempt at 256 x 256."""


def trainer_view(batch: TensorDictBase) -> TensorDictBase:
    """A collected batch without :data:`WORKER_ONLY_KEYS`: what a remote worker ships to the training process."""
    return batch.exclude(*WORKER_ONLY_KEYS)


def last_order_states(flat: TensorDictBase, workers: int) -> list[list[float]]:
    """Each worker's scene after its last attempt of a collected batch (flat [N], worker-major as every backend
    stacks it): what a resumed run's workers go on from (:meth:`~pharmapick.sim.task.PharmacyPick.scene_snapshot`)."""
    key = ("next", "order_state")
    if key not in flat.keys(include_nested=True) or flat.shape[0] % workers:
        return []
    per_worker = flat.shape[0] // workers
    return [flat[key][(w + 1) * per_worker - 1].tolist() for w in range(workers)]


def _env_factory(
    cfg: TrainConfig, seed: int, start_episode: int = 0, worker: int | None = None, order_state=None
) -> EnvBase:
    """One worker's env; a worker process (``worker`` given) first enters its own random streams; ``order_state``:
    the worker's scene where a resumed run's checkpoint left it (its work order goes on)."""
    torch.set_num_threads(1)
    if worker is not None:
        enter_worker(cfg.seed, worker, start_episode)
    env = make_pick_env(cfg, seed)
    task = env.base_env.task
    task.seeds.episode_index = start_episode  # a resumed run continues the episode sequence
    if order_state is not None:
        task.restore_scene(order_state)
        if task.seeds.episode_index != start_episode:
            raise RuntimeError(
                f"the checkpoint's scene of worker {worker or 0} is at episode {task.seeds.episode_index}, its "
                f"attempts at {start_episode}: the checkpoint does not fit this run's workers"
            )
    return env


class BackendUnavailable(RuntimeError):
    """The collection backend cannot host the workers (e.g. no Ray cluster at ``collector.ray_address``)."""


def worker_env_factories(
    cfg: TrainConfig, resume_attempts: int = 0, env_seeds: list[int] | None = None, order_states=None
) -> list:
    """One env factory per collection worker: worker i gets env seed ``env_seeds[i]`` (default: the run's ``env``
    stream i, :func:`pharmapick.seeding.run_streams`), its own noise/torch/numpy streams
    (:func:`pharmapick.seeding.enter_worker`), and continues the episode sequence of a resumed run (and its work
    order: ``order_states[i]``, :func:`last_order_states`)."""
    n = worker_count(cfg)
    env_seeds = [run_streams(cfg.seed).env(i) for i in range(n)] if env_seeds is None else env_seeds
    states = _order_states(order_states, n)
    return [partial(_env_factory, cfg, s, resume_attempts // n, i, states[i]) for i, s in enumerate(env_seeds)]


def _order_states(order_states, workers: int) -> list:
    """One scene state (or None) per worker; a checkpoint with another count of them gives none."""
    return list(order_states) if order_states and len(order_states) == workers else [None] * workers


def make_collector(
    cfg: TrainConfig, policy, resume_attempts: int = 0, env_seeds: list[int] | None = None, order_states=None
):
    """The ``collector.backend``'s collector: TorchRL ``Collector`` (one in-process mp worker),
    ``MultiSyncCollector`` (``collector.workers`` processes) or ``RayCollector`` (one Ray actor per worker);
    ``order_states``: each worker's scene where a resumed run's checkpoint left it."""
    t = cfg.trainer
    remaining = max(t.total_attempts - resume_attempts, 0)
    warmup = max(t.warmup_attempts - resume_attempts, 0)
    kwargs = dict(
        frames_per_batch=t.attempts_per_batch,  # one frame = one env step = one grasp attempt
        total_frames=remaining,
        init_random_frames=warmup or None,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=True,  # InitTracker: parameter noise resamples at episode starts
    )
    # Every backend hands the training process the same keys (on Ray the actors drop the rest before sending).
    postproc = dict(postproc=trainer_view)
    c = cfg.collector
    if c.backend == "ray":
        from pharmapick.training.ray_collection import RayUnavailable, make_ray_collector

        kwargs["init_random_frames"] = warmup
        fns = worker_env_factories(cfg, resume_attempts, env_seeds, order_states)
        ray_options = dict(address=c.ray_address, timeout_s=c.ray_timeout_s, cpus_per_worker=c.ray_cpus_per_worker)
        ray_options["worker_postproc"] = trainer_view  # each actor drops what the trainer never reads
        try:
            return make_ray_collector(fns, policy, **ray_options, **kwargs)
        except RayUnavailable as err:
            raise BackendUnavailable(str(err)) from None
    if worker_count(cfg) == 1 and env_seeds is None:
        # In-process: the training process's own streams, exactly as a run without workers draws them.
        state = _order_states(order_states, 1)[0]
        env_fn = partial(_env_factory, cfg, run_streams(cfg.seed).env(0), resume_attempts, None, state)
        return Collector(env_fn, policy, **kwargs, **postproc)
    # Workers receive the policy's parameters through shared memory; the default file-descriptor strategy
    # fails for them here ("unable to resize file ... (22)"), the file_system strategy works.
    torch.multiprocessing.set_sharing_strategy("file_system")
    fns = worker_env_factories(cfg, resume_attempts, env_seeds, order_states)
    return MultiSyncCollector(fns, policy, **kwargs, **postproc)


def make_batches(
    cfg: TrainConfig, policy, resume_attempts: int = 0, cpu_policy=None, order_states=None, behaviour_state=None
) -> CollectedBatches:
    """The collector of :func:`make_collector` and the batches the training loop learns from: overlapped with
    learning for worker processes and Ray actors when ``collector.overlap`` (the module docstring). A learner off
    the CPU (``trainer.device=cuda``) passes ``cpu_policy``, the same policy built on the CPU: the workers act with
    it, and it receives the learner's weights now and after each batch. ``behaviour_state``: the weights a resumed
    overlapped run's workers were acting with at its checkpoint (one batch staler than ``policy``'s), which its
    first collection acts with, as the uninterrupted run's did."""
    c = cfg.collector
    overlapped = c.overlap and (c.backend == "ray" or worker_count(cfg) > 1)
    behaviour = cpu_policy if cpu_policy is not None else behaviour_policy(policy) if overlapped else None
    if cpu_policy is not None:
        copy_weights(cpu_policy, policy)
    if behaviour is not None and overlapped and behaviour_state is not None:
        behaviour.load_state_dict(behaviour_state)
    collector = make_collector(cfg, behaviour if behaviour is not None else policy, resume_attempts, None, order_states)
    return CollectedBatches(collector, policy, behaviour, overlapped)
