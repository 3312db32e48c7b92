"""Evaluation episodes run in worker processes, with the results the in-process evaluation gives.

An evaluation order is fixed by its seed (``env.set_seed(first_seed + i)`` for its first episode ``i``: the scene,
the detector's errors and the deterministic policy's choices), not by the orders before it, so an order may run
anywhere (a block of :func:`episodes_per_seed` episodes; with one attempt per scene every episode is one). Each of
``n`` workers holds its own evaluation env and inference policy, built from the run's config; for an evaluation it
loads the trained weights (the loss's state: online and target networks) and runs orders ``w, w + n, w + 2n, ...``. The
caller receives every episode in episode order (:meth:`EvalWorkers.episodes`), so the metrics, the per-drug table
and the MCAP recording are those of :func:`~pharmapick.training.evaluation.evaluate` in one process.

In training (``trainer.eval_workers``) the workers are started once and live across evaluations: while the main
process evaluates, the collection workers idle, so evaluating in parallel uses the cores they leave. The
``pharmapick.evaluate`` command takes ``workers=N`` the same way.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import time
from collections.abc import Iterator
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["NOT_SENT", "EvalWorkers", "episodes_per_seed", "run_episode", "worker_of"]

NOT_SENT = (
    "segmentation",
    "candidates",
    "target_face",
    ("next", "segmentation"),
    ("next", "candidates"),
    ("next", "target_face"),
    ("next", "rgb"),
    ("next", "depth"),
    ("next", "observation"),
)
"""Keys of an episode a worker does not send back: nothing the evaluation's metrics or its MCAP recording read (the
candidate crops, the segmentation and the next-state images: 3.8 of an episode's 4.3 MB, whose pickling cost as
much as the episode)."""


def episodes_per_seed(scene) -> int:
    """Evaluation episodes per seed of a :class:`~pharmapick.sim.scenes.SceneConfig`: its work order's requests times
    the attempts each may take (``order_size * motions_per_request``), so an order ends within its block. Episode
    ``i`` runs on the scene that episode ``i - i % k`` set up on its seed as the episodes between left it (the env sets
    a scene up again by itself when an order ends earlier)."""
    return int(scene.order_size) * int(scene.motions_per_request)


def run_episode(policy, env, seed: int, fresh: bool = True) -> TensorDictBase:
    """One deterministic evaluation attempt (call under ``torch.no_grad`` and DETERMINISTIC exploration): on a
    scene set up from ``seed`` (``fresh``), or the next request of the order the env is serving (its scene as the
    requests before left it)."""
    if fresh:
        env.set_seed(seed)
    return env.rollout(1, policy, break_when_any_done=True)[0]


def worker_of(i: int, k: int, workers: int) -> int:
    """The worker that runs evaluation episode ``i``: whole orders of ``k`` requests go round the workers."""
    return (i // k) % workers


def _send(conn, obj) -> None:
    # Plain pickle bytes: ``Connection.send`` pickles with multiprocessing's ForkingPickler, for which torch moves
    # every tensor into a shared-memory segment of its own (dozens per episode), which costs more than the episode.
    conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _recv(conn):
    return pickle.loads(conn.recv_bytes())


def _serve(cfg, env_seed: int, index: int, workers: int, threads: int, conn) -> None:
    """A worker's loop: build the env and the inference policy once, then run evaluations until told to stop."""
    from pharmapick.training.factories import make_eval_policy, make_pick_env, make_training_agent

    env = None
    try:
        torch.set_num_threads(threads)  # the caller's thread count: the same kernels, the same rounding
        env = make_pick_env(cfg, seed=env_seed, selection="first", evaluation=True)
        agent = make_training_agent(cfg, env)
        policy = make_eval_policy(agent)
        _send(conn, ("ready", None))
        while True:
            try:
                job = _recv(conn)
            except (EOFError, OSError):  # the trainer went away: nothing to report to
                break
            if job is None:
                break
            state, episodes, first_seed = job
            agent.loss.load_state_dict(state)
            k = episodes_per_seed(env.base_env.task.scene)
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                for i in range(episodes):
                    if worker_of(i, k, workers) == index:
                        td = run_episode(policy, env, first_seed + i, fresh=i % k == 0)
                        _send(conn, ("episode", td.exclude(*NOT_SENT)))
    except KeyboardInterrupt:
        pass
    except BaseException as err:  # noqa: BLE001 - reported to the trainer, which raises it as one line
        message = " ".join(str(err).split())  # one line, whatever the message's own line breaks
        message = message if len(message) <= 400 else message[:400] + " ..."
        try:
            _send(conn, ("error", f"evaluation worker {index}: {type(err).__name__}: {message}"))
        except (BrokenPipeError, EOFError, OSError):
            pass
    finally:
        if env is not None:
            env.close()
        conn.close()


class EvalWorkers:
    """``workers`` evaluation processes for ``agent``'s config (``cfg``, the run's TrainConfig; see the module doc);
    each evaluation sends them the agent's weights as they are then. Use as a context manager or :meth:`close` it."""

    def __init__(self, cfg, agent, workers: int, env_seed: int, threads: int = 1) -> None:
        if workers < 1:
            raise ValueError(f"EvalWorkers needs workers >= 1, got {workers}")
        ctx = mp.get_context("spawn")  # like TorchRL's collector workers: no forked MuJoCo/EGL or torch state
        self.agent, self.workers = agent, workers
        self.episodes_per_seed = episodes_per_seed(cfg.env.scene)
        """Episodes per seed: whole blocks of them go to one worker (:func:`worker_of`)."""
        self._conns, self._procs = [], []
        try:
            for w in range(workers):
                parent, child = ctx.Pipe()
                args = (cfg, env_seed, w, workers, threads, child)
                proc = ctx.Process(target=_serve, args=args, daemon=True, name=f"pharmapick-eval-{w}")
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
        except BaseException:
            self.close()
            raise
        self._ready = False  # the workers start in the background; the first evaluation waits for them

    def _receive(self, w: int, expected: str) -> Any:
        try:
            kind, payload = _recv(self._conns[w])
        except (EOFError, OSError) as err:
            raise self._died(w) from err
        if kind == "error":
            raise RuntimeError(payload)
        if kind != expected:
            raise RuntimeError(f"evaluation worker {w} sent {kind!r}, expected {expected!r}")
        return payload

    def _died(self, w: int) -> RuntimeError:
        self._procs[w].join(timeout=2)  # reaped, so its exit code is known
        return RuntimeError(f"evaluation worker {w} died (exit code {self._procs[w].exitcode})")

    def wait_ready(self) -> None:
        """Wait until every worker has built its env and policy (the first evaluation does; call it to keep start-up
        out of a timed region)."""
        if not self._conns:
            raise RuntimeError("the evaluation workers are closed")
        if not self._ready:
            for w in range(self.workers):
                self._receive(w, "ready")
            self._ready = True

    def episodes(self, episodes: int, first_seed: int) -> Iterator[TensorDictBase]:
        """Evaluate the agent's current weights: yield episode 0, 1, ..., ``episodes - 1`` (seed ``first_seed + i``).
        Stopping early (or an error) stops the workers: their remaining episodes would answer the next call."""
        self.wait_ready()
        state = {k: v.detach().cpu() for k, v in self.agent.loss.state_dict().items()}  # workers run on the CPU
        done = 0
        try:
            for w, conn in enumerate(self._conns):
                try:
                    _send(conn, (state, episodes, first_seed))
                except OSError as err:  # a worker that died while idle
                    raise self._died(w) from err
            k = self.episodes_per_seed
            for i in range(episodes):
                yield self._receive(worker_of(i, k, self.workers), "episode")
                done += 1
        finally:
            if done < episodes:
                self.close()

    def close(self) -> None:
        """Stop the workers: an idle one exits on the stop message; one still busy with an evaluation the caller
        abandoned is terminated after a few seconds."""
        for conn in self._conns:
            try:
                _send(conn, None)
            except (BrokenPipeError, EOFError, OSError):
                pass
        deadline = time.monotonic() + 5
        for proc in self._procs:
            proc.join(timeout=max(0.0, deadline - time.monotonic()))
        for proc in self._procs:
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []

    def __enter__(self) -> EvalWorkers:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
