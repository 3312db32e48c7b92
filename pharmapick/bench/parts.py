"""Where collection time goes: exclusive wall time per part of one in-process collection worker.

:class:`PartTimer` wraps the functions that do each part of an attempt (physics, rendering, the sensor model,
detection, candidate regions, the policy, ...) for the duration of a ``with`` block. Each wrapper records its
*exclusive* time (a part called inside another is charged to itself, not to both), so the parts add up to the
wall time of the block; what no part claims is the TorchRL collector, the transforms' plumbing and TensorDict
stacking (``glue``). ``python -m pharmapick.bench collect --parts`` reports it per attempt.

The wrappers cost ~1-2 us per call (a few thousand calls per second of collection): the figures are within a
few percent of an untimed run, which the benchmark reports beside them.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["PARTS", "PartTimer", "Timed"]

_ABSENT = object()

PARTS: dict[str, tuple[str, ...]] = {
    "physics": ("mujoco:mj_step", "mujoco:mj_forward", "mujoco:mj_step1", "mujoco:mj_step2"),
    "render": ("pharmapick.sim.camera:OverheadCamera.render",),
    "calibration": ("pharmapick.sim.calibration:CalibrationRig.calibrate",),
    "sensor_model": ("pharmapick.sim.randomization:Randomizer.sense",),
    "scene_reset": ("pharmapick.sim.cell.placement:ScenePlacement.place",),
    "request_reset": (
        "pharmapick.sim.cell.placement:ScenePlacement.next_request",
        "pharmapick.sim.cell.placement:ScenePlacement.finish_request",
    ),
    "segmentation": ("pharmapick.sim.cell.sensing:geometric_segmentation",),
    "occlusion_check": ("pharmapick.sim.cell.sensing:Sensing.target_occluded",),
    "control_loop": ("pharmapick.sim.executor:GraspExecutor.execute",),
    "env_observation": ("pharmapick.envs.pick_env:PharmacyPickEnv._observation",),
    "detection": (
        "pharmapick.perception.detector.model:LearnedDetector.__call__",
        "pharmapick.perception.detectors:OracleDetector.__call__",
        "pharmapick.perception.detectors:DepthDetector.__call__",
    ),
    "candidates": ("pharmapick.perception.transforms:extract_candidates",),
    "perception_other": ("pharmapick.perception.transforms:CandidateRegions._call",),
    "action_mapping": ("pharmapick.perception.transforms:GraspActionMapping._inv_call",),
}
"""Part name -> the functions whose exclusive time it is (``module:attribute`` or ``module:Class.method``); the
policy is timed on the policy instance handed to the collector (``policy``)."""


class PartTimer:
    """Exclusive wall time and call counts per part, for the functions of :data:`PARTS` (and any added)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.attempts = 0  # the attempts and wall time of the span being timed (set by whoever times it)
        self.wall_s = 0.0
        self._stack: list[float] = []  # time spent in children of each open call

    def reset(self) -> None:
        """Forget what was timed so far (e.g. the start-up batches); the wrapped functions stay wrapped."""
        self.seconds = dict.fromkeys(self.seconds, 0.0)
        self.calls = dict.fromkeys(self.calls, 0)

    def wrap(self, part: str, fn: Callable) -> Callable:
        """``fn`` with its exclusive time charged to ``part``."""
        self.seconds.setdefault(part, 0.0)
        self.calls.setdefault(part, 0)

        def timed(*args, **kwargs):
            self._stack.append(0.0)
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                total = time.perf_counter() - t
                children = self._stack.pop()
                self.seconds[part] += total - children
                self.calls[part] += 1
                if self._stack:
                    self._stack[-1] += total

        return timed

    @contextmanager
    def patched(self, extra: dict[str, tuple[object, str]] | None = None) -> Iterator[PartTimer]:
        """Within the block every function of :data:`PARTS` (and each ``extra`` part: (object, attribute)) is timed."""
        undo: list[tuple[object, str, object]] = []  # (owner, attribute, what it was; _ABSENT: inherited)
        targets = [(part, *_resolve(path)) for part, paths in PARTS.items() for path in paths]
        targets += [(part, owner, attr) for part, (owner, attr) in (extra or {}).items()]
        try:
            for part, owner, attr in targets:
                # On a class the wrapper is a plain function, so it binds like the method it replaces.
                undo.append((owner, attr, vars(owner).get(attr, _ABSENT)))
                setattr(owner, attr, self.wrap(part, getattr(owner, attr)))
            yield self
        finally:
            for owner, attr, original in reversed(undo):
                if original is _ABSENT:
                    delattr(owner, attr)
                else:
                    setattr(owner, attr, original)

    def per_attempt_ms(self, attempts: int, wall_s: float) -> dict[str, float]:
        """Each part's ms per attempt, ``glue`` (what no part claims) and ``total``."""
        out = {part: round(1000 * s / attempts, 3) for part, s in self.seconds.items()}
        out["glue"] = round(1000 * (wall_s - sum(self.seconds.values())) / attempts, 3)
        out["total"] = round(1000 * wall_s / attempts, 3)
        return out


class Timed:
    """Wraps a callable and accumulates its wall time and a count (steps or frames: ``count`` of its arguments)."""

    def __init__(self, fn, count=lambda *a, **k: 1):
        self.fn, self.count_of = fn, count
        self.seconds, self.count = 0.0, 0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        out = self.fn(*args, **kwargs)
        self.seconds += time.perf_counter() - t
        self.count += self.count_of(*args, **kwargs)
        return out


def _resolve(path: str) -> tuple[object, str]:
    module, _, name = path.partition(":")
    owner: object = importlib.import_module(module)
    *outer, attr = name.split(".")
    for part in outer:
        owner = getattr(owner, part)
    return owner, attr
