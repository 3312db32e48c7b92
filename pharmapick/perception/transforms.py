"""TorchRL transforms: :class:`CandidateRegions` (observations) and :class:`GraspActionMapping` (actions).

Both are thin wrappers over the pure functions in :mod:`~pharmapick.perception.regions` and
:mod:`~pharmapick.perception.action_mapping`; they loop over the env's batch dims one frame at a time.

Keys written by :class:`CandidateRegions` (shapes per frame; ``Kmax``, ``Dmax`` config, ``S`` = crop size //
crop pool, the resolution the networks see):
``candidates [Kmax, C, S, S]`` float32 (C = 4, or 8 with the box-context channels), ``candidate_boxes [Kmax, 5]``,
``candidate_mask [Kmax]`` bool,
``observation [C, S, S]`` (the chosen crop), ``candidate_index [1]`` int64, ``candidate_box [5]``,
``target_box [5]`` (the chosen detection), ``image [4, H, W]`` (RGB in [0, 1] + height above table, metres),
``detections [Dmax, 8]`` (cx, cy, w, h, theta, drug, confidence, slot; zero padded),
``target_face [H, W]`` bool (the requested pack's visible top face the candidates follow and the action mapping
snaps grasps onto: its pixels in the instance segmentation when the detection names its slot; all False, i.e. not
known, otherwise),
``detection_mask [Dmax]``, ``detection_identity [Dmax, 2]`` int64 (what identity says each detection is: the
catalogue index or -1, and how it knows: an index into :data:`IDENTITY_SOURCES`),
``perception_ok [1]`` bool and ``perception_reason [1]`` int64 (a :class:`PerceptionStatus`).
"""

from __future__ import annotations

from collections.abc import Callable
from enum import IntEnum

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.transforms import Transform

from pharmapick.perception.action_mapping import ActionMappingConfig, action_to_grasp
from pharmapick.perception.depth import height_above_table, valid_depth
from pharmapick.perception.detectors import DETECTION_DIM, Detection, Frame
from pharmapick.perception.regions import crop_channels, crop_pool_problem, extract_candidates
from pharmapick.sim.outcomes import REASON_CODE, REASONS

__all__ = ["IDENTITY_SOURCES", "CandidateRegions", "GraspActionMapping", "PerceptionStatus"]

SELECTIONS: tuple[str, ...] = ("random", "first")
"""How :class:`CandidateRegions` picks the acted-on candidate: a random one or the first."""
IDENTITY_SOURCES: tuple[str, ...] = ("none", "detector", "code", "appearance")
"""How perception knows what a detection is (``detection_identity[:, 1]``): not known (a class-agnostic detection
whose code did not read), the detector's class, the pack's printed code, or its appearance against the manifest."""
_IN_KEYS = ["rgb", "depth", "intrinsics", "extrinsics", "table_height", "target_drug"]
_OPTIONAL_KEYS = ["segmentation", "box_drug", "target_slot", "episode"]
Detector = Callable[[Frame], list[Detection]]


class PerceptionStatus(IntEnum):
    """Why perception produced (or did not produce) candidates; written as ``perception_reason``."""

    OK = 0
    NO_DEPTH = 1  # empty, NaN or zero depth
    NO_DETECTIONS = 2  # no drug box found at all
    TARGET_NOT_DETECTED = 3  # boxes found, none believed to hold the requested drug
    NO_CANDIDATES = 4  # target found but no boundary / candidates inside its detection
    CODE_UNREAD = 5  # identity by code: no pack's code read as the requested drug
    EXPIRED_ONLY = 6  # identity by code: every pack of the requested drug read is expired


_STATUS_OUTCOME = {PerceptionStatus.CODE_UNREAD: "code_unread", PerceptionStatus.EXPIRED_ONLY: "expired_rejected"}
"""The episode's outcome reason when perception stops it for this status (``perception_failed`` otherwise)."""


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


def visible_face(frame: Frame, target: Detection) -> np.ndarray | None:
    """The requested pack's visible top face as a bool mask [H, W], or None where the detector cannot say.

    From the instance segmentation when the detection names its slot (the oracle detector); a detector that gives
    the visible part itself attaches it to its detection as ``visible_mask``: an [H, W] bool array, or a method
    ``visible_mask(H, W)`` (the learned detector's :class:`~pharmapick.perception.detector.model.LearnedDetection`).
    """
    own = getattr(target, "visible_mask", None)
    if callable(own):
        own = own(*frame.depth.shape[:2])
    if own is not None:
        return np.asarray(own, bool)
    if frame.segmentation is None or target.slot < 0:
        return None
    return frame.segmentation == target.slot + 1


def _choose_target(dets: list[Detection], drug: int, slot: int | None) -> Detection | None:
    """The detection of the requested drug: the requested slot if seen, else the most confident match."""
    match = [d for d in dets if d.drug == drug]
    if slot is not None:
        in_slot = [d for d in match if d.slot == slot]
        match = in_slot or match
    return max(match, key=lambda d: d.confidence) if match else None


class CandidateRegions(Transform):
    """Detect the requested drug, cut candidate regions along its boundary and pick one as ``observation``.

    What it writes is declared once, in :meth:`outputs`: the out keys, each frame's zero-filled arrays and the
    observation specs all read it. The candidate settings (spacing_px ... selection) have no defaults here:
    :class:`~pharmapick.perception.config.PerceptionConfig` holds them and builds this transform
    (:meth:`~pharmapick.perception.config.PerceptionConfig.candidate_regions`)."""

    def __init__(
        self,
        detector: Detector,
        *,
        spacing_px: int,
        crop_size: int,
        crop_pool: int,
        box_channels: bool,
        max_candidates: int,
        selection: str,
        max_detections: int = 16,
        seed: int = 0,
        with_image: bool = True,
        with_candidates: bool = True,
        candidate_kwargs: dict | None = None,
        identify: Callable[[Frame, list[Detection], int], tuple[Detection | None, int]] | None = None,
    ):
        if selection not in SELECTIONS:
            raise ValueError(f"selection must be {' or '.join(map(repr, SELECTIONS))}, got {selection!r}")
        super().__init__(in_keys=list(_IN_KEYS), out_keys=[])
        self.detector = detector
        if crop_pool_problem(crop_size, crop_pool) is not None:
            raise ValueError(f"crop_pool={crop_pool}: {crop_pool_problem(crop_size, crop_pool)}")
        self.spacing_px, self.crop_size, self.crop_pool = spacing_px, crop_size, crop_pool
        self.box_channels = box_channels
        self.channels = crop_channels(box_channels)
        self.max_candidates, self.max_detections = max_candidates, max_detections
        self.selection, self.with_image = selection, with_image
        # Training with a random candidate never reads the other crops: leaving them out saves ~2 MB a step.
        self.with_candidates = with_candidates
        self.candidate_kwargs = dict(candidate_kwargs or {})
        self.identify = identify
        """Chooses the target detection by the packs' codes (:class:`~pharmapick.perception.codes.CodeIdentifier`);
        None: by the detections' drug."""
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self._table_cache: tuple[bytes, np.ndarray] | None = None
        self.out_keys = list(self.outputs(0, 0))

    def outputs(self, height: int, width: int) -> dict[str, tuple[tuple[int, ...], type, int | None]]:
        """Every key this transform writes for one [height, width] frame: (shape, numpy dtype, number of
        categories: None for a float, 2 for a flag, n for an index)."""
        S, Km, Dm, C = self.crop_size // self.crop_pool, self.max_candidates, self.max_detections, self.channels
        layout: dict[str, tuple[tuple[int, ...], type, int | None]] = {}
        if self.with_candidates:  # training with a random candidate never reads the other crops
            layout["candidates"] = ((Km, C, S, S), np.float32, None)
        layout.update(
            candidate_boxes=((Km, 5), np.float32, None),
            candidate_mask=((Km,), np.bool_, 2),
            observation=((C, S, S), np.float32, None),
            candidate_index=((1,), np.int64, Km),
            candidate_box=((5,), np.float32, None),
            target_box=((5,), np.float32, None),
            detections=((Dm, DETECTION_DIM), np.float32, None),
            detection_mask=((Dm,), np.bool_, 2),
            detection_identity=((Dm, 2), np.int64, None),
            target_face=((height, width), np.bool_, 2),
            perception_ok=((1,), np.bool_, 2),
            perception_reason=((1,), np.int64, len(PerceptionStatus)),
            perception_outcome=((1,), np.int64, len(REASONS)),
        )
        if self.with_image:
            layout["image"] = ((4, height, width), np.float32, None)
        return layout

    def reseed(self, seed: int) -> None:
        """Reseed the candidate-selection generator (give each worker its own, e.g. from a SeedSequence)."""
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)

    def _seed_episode(self, episode: int) -> None:
        """Per-episode generators: the candidate choice from (this transform's seed, episode index), and a
        seeded detector's error model from (its own seed, episode index) through its ``seed_episode``. An
        episode's perception depends only on its index, so a resumed run sees exactly what an uninterrupted
        one would have seen."""
        self.rng = np.random.default_rng([self.seed, episode, 0])
        seed_episode = getattr(self.detector, "seed_episode", None)
        if seed_episode is not None:
            seed_episode(episode)

    def _table(self, frame: Frame) -> np.ndarray | None:
        """Table depth map from geometry, cached while K, T and the table height stay the same."""
        if frame.K is None or frame.T_world_cam is None or frame.table_height is None:
            return frame.table_depth()
        key = b"".join(np.ascontiguousarray(x).tobytes() for x in (frame.K, frame.T_world_cam))
        key += np.float64(frame.table_height or 0).tobytes() + bytes(str(frame.depth.shape), "ascii")
        if self._table_cache is None or self._table_cache[0] != key:
            self._table_cache = (key, frame.table_depth())
        return self._table_cache[1]

    def perceive(self, obs: dict[str, np.ndarray], skip: bool = False) -> dict[str, np.ndarray]:
        """All output arrays for one unbatched observation (zeros and NO_DEPTH status when `skip`): what the env step
        writes, and what :class:`pharmapick.deploy.GraspPlanner` reads for a camera frame."""
        Km, Dm = self.max_candidates, self.max_detections
        if "episode" in obs and not skip:
            self._seed_episode(int(np.ravel(obs["episode"])[0]))
        frame = Frame.from_mapping(obs)
        H, W = frame.depth.shape
        out = {key: np.zeros(shape, dtype) for key, (shape, dtype, _) in self.outputs(H, W).items()}
        out["perception_reason"][0] = PerceptionStatus.NO_DEPTH
        out["perception_outcome"][0] = REASON_CODE["perception_failed"]
        table = self._table(frame) if not skip and valid_depth(frame.depth).any() else None
        if self.with_image:
            img = out["image"]
            img[:3] = np.moveaxis(frame.rgb, -1, 0) * np.float32(1 / 255)
            if table is not None:
                img[3] = height_above_table(frame.depth, table)
        if table is None:
            return out
        dets = self.detector(frame)[:Dm]
        for i, d in enumerate(dets):
            out["detections"][i] = d.to_array()
        out["detection_mask"][: len(dets)] = True
        drug = int(np.ravel(obs["target_drug"])[0])
        identity = out["detection_identity"]
        identity[:, 0] = -1
        if self.identify is not None:
            target, status = self.identify(frame, dets, drug) if dets else (None, PerceptionStatus.NO_DETECTIONS)
            for read in getattr(self.identify, "last_reads", None) or []:
                if read.index < Dm and read.drug is not None and read.source in IDENTITY_SOURCES:
                    identity[read.index] = (read.drug, IDENTITY_SOURCES.index(read.source))
        else:
            for i, d in enumerate(dets):
                identity[i] = (d.drug, IDENTITY_SOURCES.index("detector"))
            slot = int(np.ravel(obs["target_slot"])[0]) if "target_slot" in obs else None
            target = _choose_target(dets, drug, slot)
            status = PerceptionStatus.TARGET_NOT_DETECTED if dets else PerceptionStatus.NO_DETECTIONS
        if target is None:
            out["perception_reason"][0] = status
            out["perception_outcome"][0] = REASON_CODE[_STATUS_OUTCOME.get(status, "perception_failed")]
            return out
        out["target_box"][:] = target.box
        face = visible_face(frame, target)
        if face is not None:
            out["target_face"][:] = face
        cands = extract_candidates(
            frame.rgb,
            frame.depth,
            target.box,
            spacing_px=self.spacing_px,
            crop_size=self.crop_size,
            pool=self.crop_pool,
            box_channels=self.box_channels,
            table_depth=table,
            max_candidates=Km,
            face=face,
            **self.candidate_kwargs,
        )
        k = len(cands)
        if k == 0:
            out["perception_reason"][0] = PerceptionStatus.NO_CANDIDATES
            return out
        if self.with_candidates:
            out["candidates"][:k] = cands.crops
        out["candidate_boxes"][:k] = cands.boxes
        out["candidate_mask"][:k] = True
        idx = int(self.rng.integers(k)) if self.selection == "random" else 0
        out["observation"][:] = cands.crops[idx]
        out["candidate_index"][0] = idx
        out["candidate_box"][:] = cands.boxes[idx]
        out["perception_ok"][0] = True
        out["perception_reason"][0] = PerceptionStatus.OK
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch = next_tensordict.batch_size
        keys = [k for k in _IN_KEYS + _OPTIONAL_KEYS if k in next_tensordict.keys()]
        flat = next_tensordict.select(*keys).reshape(-1)
        done = next_tensordict.get("done", None)
        done = done.reshape(-1).tolist() if done is not None else [False] * flat.shape[0]
        # A terminal observation is never acted on (nor bootstrapped from): skip its perception work.
        arrays = {k: _np(flat.get(k)) for k in keys}  # one conversion per key, not per key and frame
        results = [self.perceive({k: v[i] for k, v in arrays.items()}, skip=done[i]) for i in range(flat.shape[0])]
        device = next_tensordict.device
        for key in results[0]:
            stacked = torch.from_numpy(np.stack([r[key] for r in results]))
            next_tensordict.set(key, stacked.reshape(*batch, *stacked.shape[1:]).to(device))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Apply to a tensordict outside an env (e.g. recorded observations)."""
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        b, dev = observation_spec.shape, observation_spec.device
        H, W = observation_spec["rgb"].shape[-3:-1]
        for key, (shape, dtype, categories) in self.outputs(H, W).items():
            tdtype = torch.from_numpy(np.zeros(0, dtype)).dtype
            if categories is None:
                observation_spec[key] = Unbounded(shape=(*b, *shape), dtype=tdtype, device=dev)
            else:
                observation_spec[key] = Categorical(categories, shape=(*b, *shape), dtype=tdtype, device=dev)
        return observation_spec


class GraspActionMapping(Transform):
    """Inverse transform: policy ``action [6]`` in [-1, 1] -> env ``action [4]`` = world (x, y, z, yaw).

    Reads ``candidate_box``, ``depth``, ``intrinsics``, ``extrinsics`` and (where present) ``target_face`` from the same
    tensordict (a grasp pixel off the requested pack's visible face moves onto it), writes the
    world pose to ``grasp_pose [4]`` and the image grasp rectangle to ``grasp_rect [5]`` (both copied into the
    step's ``next`` data). Where the mapping is undefined (no valid depth at the pixel) the pose falls back to
    the centre of the env's action box; world poses are clipped to the env's action bounds when it has them.
    """

    def __init__(self, cfg: ActionMappingConfig | None = None, *, action_key: str = "action"):
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.cfg = cfg or ActionMappingConfig()
        self.action_key = action_key
        self._env_low: np.ndarray | None = None
        self._env_high: np.ndarray | None = None
        self._bounds_read = False

    def _map_frame(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        face = obs.get("target_face")
        pose = action_to_grasp(
            obs["action"],
            obs["candidate_box"],
            obs["depth"],
            obs["intrinsics"],
            obs["extrinsics"],
            self.cfg,
            face=None if face is None else face.reshape(face.shape[:2]),
        )
        world, rect = pose.world, pose.rect
        if not pose.valid:
            mid = 0.0 if self._env_low is None else (self._env_low + self._env_high) / 2
            world = np.where(np.isfinite(world), world, mid)
        if self._env_low is not None:
            world = np.clip(world, self._env_low, self._env_high)
        return world.astype(np.float32), np.nan_to_num(rect).astype(np.float32)

    def _read_env_bounds(self) -> None:
        if self._bounds_read or self.parent is None:
            return
        self._bounds_read = True
        spec = self.parent.full_action_spec[self.action_key]
        if isinstance(spec, Bounded):
            self._env_low = _np(spec.space.low).reshape(-1, 4)[0].astype(np.float64)
            self._env_high = _np(spec.space.high).reshape(-1, 4)[0].astype(np.float64)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._read_env_bounds()
        keys = [self.action_key, "candidate_box", "depth", "intrinsics", "extrinsics"]
        keys += [k for k in ("target_face",) if k in tensordict.keys()]
        batch = tensordict.batch_size
        flat = tensordict.select(*keys).reshape(-1)
        arrays = {k: _np(flat.get(k)) for k in keys}
        mapped = []
        for i in range(flat.shape[0]):
            obs = {k: v[i] for k, v in arrays.items()}
            obs["action"] = obs.pop(self.action_key)
            mapped.append(self._map_frame(obs))
        dtype, dev = tensordict.get(self.action_key).dtype, tensordict.device
        world = torch.from_numpy(np.stack([m[0] for m in mapped])).reshape(*batch, 4)
        rect = torch.from_numpy(np.stack([m[1] for m in mapped])).reshape(*batch, 5)
        tensordict.set(self.action_key, world.to(device=dev, dtype=dtype))
        tensordict.set("grasp_pose", world.to(dev))
        tensordict.set("grasp_rect", rect.to(dev))
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for key in ("grasp_pose", "grasp_rect"):
            next_tensordict.set(key, tensordict.get(key))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        b, dev = tensordict_reset.batch_size, tensordict_reset.device
        tensordict_reset.set("grasp_pose", torch.zeros(*b, 4, device=dev))
        tensordict_reset.set("grasp_rect", torch.zeros(*b, 5, device=dev))
        return tensordict_reset

    def transform_action_spec(self, action_spec: Composite) -> Composite:
        base = action_spec[self.action_key]
        shape = (*base.shape[:-1], 6)
        action_spec[self.action_key] = Bounded(-1.0, 1.0, shape=shape, dtype=torch.float32, device=base.device)
        return action_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        b, dev = observation_spec.shape, observation_spec.device
        observation_spec["grasp_pose"] = Unbounded(shape=(*b, 4), dtype=torch.float32, device=dev)
        observation_spec["grasp_rect"] = Unbounded(shape=(*b, 5), dtype=torch.float32, device=dev)
        return observation_spec
