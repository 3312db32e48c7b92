"""Collection on Ray (``collector.backend=ray``): TorchRL's ``RayCollector``, one actor per worker, on a local Ray
started here or on an existing cluster (``collector.ray_address``).

* :func:`probe` is what config validation calls: the cluster at ``ray_address`` answers within the timeout, or a
  one-line reason naming the address (before a run directory holds anything).
* :func:`connect` joins that cluster (or starts a local Ray with exactly the CPUs the workers reserve) and checks it
  has the CPUs the workers need: a worker actor that cannot be placed would wait forever.
* :func:`make_ray_collector` builds the collector from the same env factories and exploration policy as the
  multi-process backend; the policy's weights (clean and perturbed actor, sigma) reach the actors through TorchRL's
  ``RayWeightSyncScheme`` on every ``update_policy_weights_()``.

On a cluster, every node needs the same pharmapick install (the actors import it) and ``MUJOCO_GL`` set. ``ray start``
turns Ray's token authentication on; a client joining it by address needs ``RAY_AUTH_MODE=token`` in its environment
(Ray reads it when imported, and never enables it by itself for an explicit address) and the head's token.
"""

from __future__ import annotations

import math
import os
import socket
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import ray
from torchrl.collectors import Collector
from torchrl.collectors.distributed import RayCollector

__all__ = ["RayUnavailable", "connect", "make_ray_collector", "probe"]

LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2
"""Object store of a local Ray: batches of crops are small, and Ray's default (30% of RAM) would claim /dev/shm."""


class RayUnavailable(RuntimeError):
    """The Ray cluster cannot be reached or cannot host the workers (a one-line message naming the address)."""


def _resolve(address: str) -> str:
    """``auto`` -> the address Ray itself would join (``RAY_ADDRESS``, else the cluster ``ray start`` recorded on
    this machine); ``host:port`` as given."""
    if address != "auto":
        return address
    if os.environ.get("RAY_ADDRESS"):
        return os.environ["RAY_ADDRESS"]
    current = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"  # written by `ray start --head`
    recorded = current.read_text().strip() if current.is_file() else ""
    if recorded:
        return recorded
    raise RayUnavailable(
        "collector.ray_address=auto: no Ray cluster runs on this machine and RAY_ADDRESS is not set "
        "(start one with `ray start --head`, or drop collector.ray_address for a local Ray)"
    )


def probe(address: str, timeout_s: float) -> str | None:
    """None if the cluster's head at ``address`` accepts a connection within ``timeout_s``, else why not."""
    try:
        resolved = _resolve(address)
    except RayUnavailable as err:
        return str(err)
    host, _, port = resolved.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return f"collector.ray_address={address}: expected host:port (e.g. 10.0.0.1:6379) or auto"
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            return None
    except OSError as err:
        reason = "no answer" if isinstance(err, TimeoutError) else (err.strerror or type(err).__name__).lower()
        return (
            f"collector.ray_address={address}: no Ray cluster at {host}:{port} ({reason} within {timeout_s:g} s); "
            "start its head with `ray start --head`"
        )


def connect(address: str | None, timeout_s: float, cpus_needed: float) -> bool:
    """Join the cluster at ``address`` (or start a local Ray when None); True if this call started Ray.

    Raises :class:`RayUnavailable` when the cluster cannot be reached or has fewer than ``cpus_needed`` CPUs."""
    if ray.is_initialized():
        started = False
    elif address is None:
        ray.init(
            num_cpus=max(1, math.ceil(cpus_needed)),  # the workers reserve exactly these (oversubscribed like mp)
            include_dashboard=False,
            object_store_memory=LOCAL_OBJECT_STORE_BYTES,
        )
        started = True
    else:
        problem = probe(address, timeout_s)
        if problem is not None:
            raise RayUnavailable(problem)
        try:
            ray.init(address=_resolve(address))
        except ConnectionError as err:
            hint = ""
            if os.environ.get("RAY_AUTH_MODE", "").lower() != "token":
                hint = " (a cluster with token authentication, Ray's default, needs RAY_AUTH_MODE=token here)"
            raise RayUnavailable(f"collector.ray_address={address}: {str(err).splitlines()[0]}{hint}") from None
        started = False
    # A node's resources reach the cluster's view shortly after ray.init (seconds on a loaded machine): wait for them.
    deadline = time.monotonic() + timeout_s
    while (total := ray.available_resources().get("CPU", 0.0)) < cpus_needed and time.monotonic() < deadline:
        time.sleep(0.2)
    if total < cpus_needed:
        if started:
            ray.shutdown()
        where = address or "the local Ray"
        raise RayUnavailable(
            f"collector: {where} has {total:g} free CPUs, but the workers reserve {cpus_needed:g} "
            "(collector.workers x collector.ray_cpus_per_worker)"
        )
    return started


class _RayWorker(Collector):
    """The collector each Ray actor runs: TorchRL's ``Collector`` with a one-line repr, which Ray prints before
    every line an actor logs."""

    def __repr__(self) -> str:
        return "pharmapick.RayWorker"


class _PharmapickRayCollector(RayCollector):
    """``RayCollector`` that also stops the local Ray it runs on when this process started it."""

    owns_ray: bool = False

    def shutdown(self, timeout: float | None = None, shutdown_ray: bool | None = None) -> None:
        # RayCollector calls shutdown(shutdown_ray=False) itself when its frames are collected; the owner's
        # shutdown() (shutdown_ray None) after that still has to stop the local Ray.
        if not getattr(self, "_closed", False):
            self._closed = True
            super().shutdown(timeout=timeout, shutdown_ray=False)
        if shutdown_ray or (shutdown_ray is None and self.owns_ray):
            if ray.is_initialized():
                ray.shutdown()


def make_ray_collector(
    env_factories: Sequence[Callable],
    policy,
    *,
    address: str | None,
    timeout_s: float,
    cpus_per_worker: float,
    worker_postproc: Callable | None = None,
    **collector_kwargs,
) -> RayCollector:
    """A synchronous ``RayCollector``: one actor per env factory, each batch the stack of theirs (worker-major,
    like ``MultiSyncCollector``). ``collector_kwargs`` are the usual collector arguments (frames_per_batch,
    total_frames, init_random_frames, exploration_type, ...); ``worker_postproc`` runs in each actor on its batch
    before the batch leaves it (e.g. dropping keys the driver never reads, so they are never serialised)."""
    owns = connect(address, timeout_s, cpus_per_worker * len(env_factories))
    inner = {
        "auto_register_policy_transforms": collector_kwargs.pop("auto_register_policy_transforms", False),
        "postproc": worker_postproc,
    }
    try:
        collector = _PharmapickRayCollector(
            list(env_factories),
            policy,
            collector_class=_RayWorker,
            collector_kwargs=inner,
            remote_configs={"num_cpus": cpus_per_worker, "num_gpus": 0},
            sync=True,
            **collector_kwargs,
        )
        collector.owns_ray = owns
        # The first sync connects every actor to the weights (and fails here, not mid-run, if one cannot start).
        collector.update_policy_weights_()
    except BaseException:
        if owns:
            ray.shutdown()
        raise
    return collector
