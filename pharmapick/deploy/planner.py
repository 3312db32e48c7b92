"""From a camera frame to ranked grasps, without the simulator: :class:`GraspPlanner`.

The planner runs exactly what an evaluation episode runs on its observation, and nothing re-implemented:
:meth:`~pharmapick.perception.transforms.CandidateRegions.perceive` (detection, the target's choice, candidate
regions along its boundary), the evaluation policy itself (:class:`~pharmapick.agents.inference.InferencePolicy`:
Q(c, mu(c)) over every candidate, the clean actor, the critic's refinement where ``algo.refine_samples`` asks for it,
in the networks evaluation acts with), then :func:`~pharmapick.perception.action_mapping.action_to_grasp`. So the
best grasp of :meth:`GraspPlanner.plan` is the grasp the evaluation policy would execute on that frame; the next
``top_k - 1`` are the other candidates in the order of the same score.

A frame is ``rgb`` uint8 [H, W, 3], ``depth`` float32 [H, W] z-depth in metres (0 or NaN: no reading),
``intrinsics`` K 3x3 (pixels) and ``extrinsics`` the 4x4 world-from-camera transform (OpenCV camera axes: x right,
y down, z forward), optionally the table plane's world height (otherwise a plane is fitted to the depth). Poses are
world (x, y, z, yaw): the suction point and the cup's yaw about world z. The frame must have the size the policy was
trained on (its crops are cut in pixels); :func:`~pharmapick.deploy.frames.resize_frame` rescales a frame and its K.

The simulator's oracle detector reads its segmentation, which a camera frame does not have: a policy trained with
it plans with the learned detector (the shipped weights), as ``detector=learned`` evaluation does.

Coded stock (a policy trained with ``catalogue=generated``): the pack to pick is chosen by its printed GS1 code, as
the env's perception chooses it (:class:`~pharmapick.perception.codes.CodeIdentifier` over the same detections):
``plan`` then also takes the full-resolution sensor (``hires`` and its ``scale``, or a ``view`` callback), the tote's
``manifest`` (its SKUs: the GTIN table; the policy's catalogue without one) and ``today`` (see
:mod:`pharmapick.deploy.coded`); the requested drug is a manifest name or GTIN, and an empty plan's reason can also
be ``code_unread`` (no code read as the requested GTIN) or ``expired_only`` (only expired packs of it read).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pharmapick.agents import InferencePolicy
from pharmapick.deploy.coded import View, check_sensor, check_today, tote_catalogue
from pharmapick.deploy.pack import PolicySource, identity_info, load_pack
from pharmapick.devices import resolve_device
from pharmapick.perception.action_mapping import action_to_grasp
from pharmapick.perception.codes import CodeIdentifier
from pharmapick.perception.config import DetectorConfig, PerceptionConfig, make_detector
from pharmapick.perception.detector.model import ort_session, sha256_of
from pharmapick.perception.identity import PackIdentifier
from pharmapick.perception.regions import crop_channels
from pharmapick.perception.transforms import PerceptionStatus
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.stock import make_catalogue
from pharmapick.validation import typed_config

__all__ = [
    "DETECTOR_WEIGHTS",
    "MANIFEST",
    "POLICY_ONNX",
    "Grasp",
    "GraspPlanner",
    "OnnxGraspPlanner",
    "Plan",
    "check_frame",
]

_LOG = logging.getLogger("pharmapick.deploy")
MAX_TOP_K = 64
MANIFEST = "manifest.json"
POLICY_ONNX = "policy.onnx"
DETECTOR_WEIGHTS = "detector.pt"
"""The files of a ``python -m pharmapick.export`` directory :class:`OnnxGraspPlanner` reads (with the detector's
graph and config beside its weights)."""


@dataclass(frozen=True)
class Grasp:
    """One planned grasp: the world pose to execute and where it came from."""

    x: float
    y: float
    z: float
    yaw: float
    """World suction point (m) and the cup's yaw about world z (rad)."""
    q: float
    """The critic's Q(c, mu(c)) of its candidate: the evaluation policy's ranking score (higher first)."""
    candidate: int
    """Index of its candidate region among the target's candidates."""
    candidate_box: tuple[float, ...]
    """The candidate region (cx, cy, w, h, theta) in pixels, radians."""
    pixel: tuple[float, float]
    """The suction point in the image (u, v)."""
    rect: tuple[float, ...]
    """The grasp rectangle in the image (cx, cy, w, h, theta)."""
    action: tuple[float, ...]
    """The policy's 6-d action in [-1, 1] inside the candidate (the paper's nx, ny, nz, nw, nh, ntheta)."""

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x, y, z, yaw)."""
        return (self.x, self.y, self.z, self.yaw)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {**asdict(self), "pose": list(self.pose)}


@dataclass
class Plan:
    """What :meth:`GraspPlanner.plan` returns: the best ``top_k`` grasps (best first), or none with the reason."""

    drug: str
    grasps: list[Grasp]
    reason: str
    """``ok``, or why there is no grasp: ``no_depth``, ``no_detections``, ``target_not_detected``,
    ``no_candidates``, ``no_valid_depth_at_grasps``; with coded stock also ``code_unread`` (no pack's code read as
    the requested GTIN) and ``expired_only`` (every pack of it read is expired on ``today``)."""
    detection: dict[str, Any] | None = None
    """The requested drug's detection the candidates follow: box (cx, cy, w, h, theta), confidence."""
    detections: int = 0
    candidates: int = 0
    policy_candidate: int | None = None
    """The candidate the evaluation policy acts in (the highest Q); it is ``grasps[0]`` unless its grasp pixel has no
    valid depth (such grasps are left out; the simulator's action mapping falls back to the workspace centre)."""
    ms: dict[str, float] = field(default_factory=dict)
    """Wall time of the parts of the call: perception (detection, code reads and candidates), policy, mapping,
    total."""
    code: dict[str, Any] | None = None
    """Coded stock: the chosen pack's code (gtin, expiry, batch, serial), the pack the detection is of."""
    codes: list[dict[str, Any]] | None = None
    """Coded stock: every code read, in reading order: the detection's index and box, the code (None: nothing
    decoded), the manifest SKU its GTIN names (None: not the tote's) and whether it is expired on ``today``."""
    today: str | None = None
    """Coded stock: the dispensing date FEFO and expiry were judged on."""

    @property
    def best(self) -> Grasp | None:
        """The grasp the evaluation policy would execute, or None."""
        return self.grasps[0] if self.grasps else None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "drug": self.drug,
            "reason": self.reason,
            "grasps": [g.to_dict() for g in self.grasps],
            "detection": self.detection,
            "detections": self.detections,
            "candidates": self.candidates,
            "policy_candidate": self.policy_candidate,
            "ms": {k: round(v, 3) for k, v in self.ms.items()},
            "code": self.code,
            "codes": self.codes,
            "today": self.today,
        }


def check_frame(
    rgb: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The frame as the planner reads it (uint8 rgb, float32 depth, float64 K and T), or a one-line ValueError
    saying what is wrong: shapes, dtypes, negative or infinite depth (0 and NaN mark missing readings), a K or T
    that is not finite, a rotation that is not orthonormal."""
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be [H, W, 3], got shape {list(rgb.shape)}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8 (0-255), got {rgb.dtype}")
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth must be [H, W] = {list(rgb.shape[:2])} like rgb, got shape {list(depth.shape)}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be float metres (float32), got {depth.dtype}; a uint16 PNG in mm: load_depth_png")
    depth = depth.astype(np.float32, copy=False)
    if np.isinf(depth).any():
        raise ValueError("depth has infinite values; mark missing readings with 0 or NaN")
    if (depth[np.isfinite(depth)] < 0).any():
        raise ValueError("depth has negative values; depth is the z-distance from the camera in metres")
    K = np.asarray(intrinsics, dtype=np.float64)
    T = np.asarray(extrinsics, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"intrinsics must be a finite 3x3 K with fx, fy > 0, got {K.tolist()}")
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"extrinsics must be a finite 4x4 world-from-camera transform, got shape {list(T.shape)}")
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6) or not np.allclose(R @ R.T, np.eye(3), atol=1e-3):
        raise ValueError("extrinsics must be rigid: an orthonormal rotation and a last row of 0 0 0 1")
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), K, T


class GraspPlanner:
    """Perception and the trained policy for one camera: ``plan(rgb, depth, K, T, drug, top_k)`` -> :class:`Plan`.

    Build it with :meth:`from_checkpoint` (a training checkpoint or run directory), :meth:`from_pretrained` (the
    policy shipped in the package) or :meth:`from_export` (an ``python -m pharmapick.export`` directory, on
    onnxruntime). Not thread-safe: one plan at a time per planner (the server serialises its calls).
    """

    def __init__(self, source: PolicySource, *, device: str = "cpu", detector_runtime: str = "auto") -> None:
        cfg = source.config
        self.source = source
        self.device = resolve_device(device)
        self.perception: PerceptionConfig = typed_config(PerceptionConfig, cfg.get("perception"))
        env = cfg.get("env", {})
        self.catalogue: Catalogue = make_catalogue(cfg.get("catalogue"), env.get("catalogue"))
        self.coded = self.catalogue.coded
        """Trained on coded packs: ``plan`` identifies the requested pack by its printed code (module docstring)."""
        self.image_size = (int(env.get("camera_height", 256)), int(env.get("camera_width", 256)))
        detector_cfg = self._detector_config(detector_runtime)
        self.detector_name = detector_cfg.name
        self.layout = (env.get("scene") or {}).get("layout")
        """The scene layout the policy was trained on (the shipped detector weights depend on it: the tote's)."""
        detector = make_detector(detector_cfg, self.catalogue, layout=self.layout)
        packs = (env.get("scene") or {}).get("n_boxes")
        self.regions = self.perception.candidate_regions(detector, selection="first", packs=packs)  # all scored
        self.mapping = self.perception.action_mapping()
        p = self.perception
        side = p.crop_size // p.crop_pool
        self.crop_shape = (crop_channels(p.box_channels), side, side)
        """A candidate crop's (C, S, S): the policy's input."""
        self.algo: str = cfg["algo"]["name"]
        self.eval_networks: str = ""
        self._load_policy(cfg, source.agent_state)

    # -- construction -------------------------------------------------------------------------------------------
    def _detector_config(self, runtime: str) -> DetectorConfig:
        det = self.perception.detector
        if det.name == "oracle":  # the simulator's segmentation: a camera frame gets the learned detector
            return DetectorConfig(name="learned", runtime=runtime)
        return DetectorConfig(name=det.name, weights=det.weights, runtime=runtime)

    def _load_policy(self, cfg: dict, state: dict) -> None:
        """The evaluation policy of the agent's config and state, on this planner's device (the torch path)."""
        self.policy = InferencePolicy.from_state(cfg["algo"], state, self.crop_shape, self.device)
        self.eval_networks = self.policy.eval_networks

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", detector_runtime: str = "auto") -> GraspPlanner:
        """A planner for a training checkpoint (a ``step-*.torchrl``, ``checkpoints/last`` or a run directory)."""
        from pharmapick.training.checkpoint import load_checkpoint

        state, meta, directory = load_checkpoint(path)
        return cls(
            PolicySource(meta["config"], state["agent"], str(directory)),
            device=device,
            detector_runtime=detector_runtime,
        )

    @classmethod
    def from_pretrained(
        cls, path: str | Path | None = None, device: str = "cpu", detector_runtime: str = "auto"
    ) -> GraspPlanner:
        """The policy shipped in the package (``pharmapick/deploy/pretrained/``: see its ``policy.json`` for the
        command that made it and its evaluation), or a pack written by ``python -m pharmapick.deploy pack``."""
        return cls(load_pack(path), device=device, detector_runtime=detector_runtime)

    @classmethod
    def from_export(cls, directory: str | Path) -> GraspPlanner:
        """The planner of an ``python -m pharmapick.export`` directory: detector and policy on onnxruntime."""
        return OnnxGraspPlanner.from_directory(directory)

    # -- inference ----------------------------------------------------------------------------------------------
    def score(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actions [K, 6], Q [K]) of candidate crops [K, C, S, S]: the evaluation policy's action in each candidate
        and its ranking score Q(c, mu(c)) (:meth:`~pharmapick.agents.inference.InferencePolicy.score`)."""
        actions, q = self.policy.score(torch.from_numpy(np.ascontiguousarray(crops, dtype=np.float32)))
        return actions.numpy(), q.numpy()

    def drug_index(self, drug: str | int, catalogue: Catalogue | None = None) -> int:
        """The index of ``drug`` in ``catalogue`` (a tote's manifest; the policy's catalogue by default): a name, a
        GTIN (digits; coded stock) or an index into the policy's catalogue (an int); unknown: a one-line ValueError."""
        if isinstance(drug, int | np.integer) and not isinstance(drug, bool):
            if not 0 <= int(drug) < len(self.catalogue):
                raise ValueError(f"drug index {drug} is outside the catalogue (0..{len(self.catalogue) - 1})")
            if catalogue is None:
                return int(drug)
            drug = self.catalogue.names[int(drug)]
        cat = self.catalogue if catalogue is None else catalogue
        names = cat.names
        if drug in names:
            return names.index(drug)
        if cat.coded and str(drug).isdigit() and cat.by_gtin(str(drug)) is not None:
            return int(cat.by_gtin(str(drug)))
        where = "this policy's catalogue" if catalogue is None else "the tote's manifest"
        shown = names if len(names) <= 30 else [*names[:30], f"... ({len(names)} in all)"]
        raise ValueError(f"unknown drug {drug!r}; {where}: {', '.join(shown)}")

    def plan(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        intrinsics: np.ndarray,
        extrinsics: np.ndarray,
        drug: str | int,
        top_k: int = 5,
        table_height: float | None = None,
        *,
        hires: np.ndarray | None = None,
        scale: int | None = None,
        view: View | None = None,
        manifest: Any = None,
        today: str | None = None,
    ) -> Plan:
        """The best ``top_k`` grasps for ``drug`` on this frame, best first (see the module docstring).

        Coded stock only (a policy trained on ``catalogue=generated``): ``hires`` (the full sensor, uint8
        [s*H, s*W, 3]; ``scale`` s, or its size's ratio to the frame) or ``view`` (a window callback, with its
        ``scale``), the tote's ``manifest`` (None: the policy's catalogue) and ``today`` (ISO date; or the
        manifest's): :mod:`pharmapick.deploy.coded`."""
        t0 = time.perf_counter()
        if not 1 <= int(top_k) <= MAX_TOP_K:
            raise ValueError(f"top_k must be 1..{MAX_TOP_K}, got {top_k}")
        rgb, depth, K, T = check_frame(rgb, depth, intrinsics, extrinsics)
        if rgb.shape[:2] != self.image_size:
            h, w = self.image_size
            raise ValueError(
                f"the frame is {rgb.shape[0]}x{rgb.shape[1]} but this policy was trained on {h}x{w} frames (its crops "
                "are cut in pixels); rescale the frame and K first (pharmapick.deploy.resize_frame)"
            )
        identify, stock = None, self.catalogue
        if self.coded:
            stock, listed_today = (self.catalogue, None) if manifest is None else tote_catalogue(manifest, stock)
            today = check_today(listed_today if today is None else today)
            window, s = check_sensor(hires, scale, view, rgb.shape[:2])
            identify = CodeIdentifier(window, s, stock, today)
            known = set(self.catalogue.names)
            if manifest is not None and self.perception.identify_by_appearance and set(stock.names) <= known:
                # every SKU of the tote has its master data (colours, size): appearance where no code of it reads
                skus = list(range(len(stock)))
                identify = PackIdentifier(identify, lambda: skus)
        elif hires is not None or view is not None or manifest is not None or today is not None:
            raise ValueError(
                "hires, view, manifest and today are for coded stock (a policy trained on catalogue=generated); this "
                "policy identifies packs by the detector's class (catalogue=paper)"
            )
        index = self.drug_index(drug, None if manifest is None else stock)
        name = stock.names[index]
        obs = {
            "rgb": rgb,
            "depth": depth[..., None],
            "intrinsics": K.astype(np.float32),
            "extrinsics": T.astype(np.float32),
            "target_drug": np.array([index]),
        }
        if table_height is not None:
            if not np.isfinite(table_height):
                raise ValueError(f"table_height must be finite metres, got {table_height}")
            obs["table_height"] = np.array([table_height], np.float32)
        self.regions.identify = identify
        out = self.regions.perceive(obs)
        t1 = time.perf_counter()
        ms = {"perception": 1e3 * (t1 - t0)}
        k = int(out["candidate_mask"].sum())
        n_det = int(out["detection_mask"].sum())
        detection = None
        if out["perception_reason"][0] not in (
            PerceptionStatus.NO_DEPTH,
            PerceptionStatus.NO_DETECTIONS,
            PerceptionStatus.TARGET_NOT_DETECTED,
            PerceptionStatus.CODE_UNREAD,
            PerceptionStatus.EXPIRED_ONLY,
        ):
            box = out["target_box"]
            conf = [d[6] for d in out["detections"][:n_det] if np.allclose(d[:5], box)]
            detection = {"box": [float(v) for v in box], "confidence": float(conf[0]) if conf else None}
        coded = {} if identify is None else self._code_reads(identify, out, n_det, stock, today, detection)
        if not out["perception_ok"][0]:
            reason = PerceptionStatus(int(out["perception_reason"][0])).name.lower()
            ms["total"] = ms["perception"]
            return Plan(name, [], reason, detection, n_det, 0, None, ms, **coded)
        actions, q = self.score(out["candidates"][:k])
        t2 = time.perf_counter()
        face = out["target_face"] if out["target_face"].any() else None
        boxes = out["candidate_boxes"][:k]
        pose = action_to_grasp(actions, boxes, depth, K, T, self.mapping, face=face)
        order = [i for i in np.argsort(-q, kind="stable") if pose.valid[i]][: int(top_k)]
        grasps = [
            Grasp(
                *(float(v) for v in pose.world[i]),
                q=float(q[i]),
                candidate=int(i),
                candidate_box=tuple(float(v) for v in boxes[i]),
                pixel=(float(pose.rect[i, 0]), float(pose.rect[i, 1])),
                rect=tuple(float(v) for v in pose.rect[i]),
                action=tuple(float(v) for v in actions[i]),
            )
            for i in order
        ]
        t3 = time.perf_counter()
        ms.update(policy=1e3 * (t2 - t1), mapping=1e3 * (t3 - t2), total=1e3 * (t3 - t0))
        chosen = int(np.argmax(q))  # the evaluation selector's choice (torch's max: the first of equal values)
        reason = "ok" if grasps else "no_valid_depth_at_grasps"
        return Plan(name, grasps, reason, detection, n_det, k, chosen, ms, **coded)

    @staticmethod
    def _code_reads(
        identify: CodeIdentifier | PackIdentifier,
        out: dict,
        n_det: int,
        stock: Catalogue,
        today: str,
        detection: dict | None,
    ) -> dict[str, Any]:
        """The coded fields of a :class:`Plan`: every read of ``identify``'s last call and the chosen pack's code."""
        dets = out["detections"][:n_det]
        target = None
        if detection is not None:
            same = [i for i in range(n_det) if np.allclose(dets[i, :5], out["target_box"])]
            target = same[0] if same else None
        reads, code = [], None
        for r in identify.last_reads:
            c = None if r.code is None else asdict(r.code)
            sku = r.drug if r.code is None else stock.by_gtin(r.code.gtin)  # by appearance: no code
            reads.append(
                {
                    "detection": int(r.index),
                    "box": [float(v) for v in dets[r.index, :5]] if r.index < n_det else None,
                    "code": c,
                    "sku": None if sku is None else stock.names[sku],
                    "identity": r.source,
                    "expired": None if r.code is None else bool(r.code.expired(today)),
                }
            )
            if target is not None and r.index == target:
                code = c
        return {"code": code, "codes": reads, "today": today}

    def describe(self) -> dict[str, Any]:
        """What this planner is (for ``/health`` and manifests)."""
        return {
            "origin": self.source.origin,
            "algo": self.algo,
            "eval_networks": self.eval_networks,
            "runtime": "torch",
            "detector": self.detector_name,
            "catalogue": self.catalogue.names,
            "image_size": list(self.image_size),
            "device": str(self.device),
            "identity": identity_info(self.catalogue, self.source.config),
        }


class OnnxGraspPlanner(GraspPlanner):
    """:class:`~pharmapick.deploy.GraspPlanner` with the policy (and the learned detector) on onnxruntime.

    ``policy.onnx`` is the graph of the evaluation policy's acting networks
    (:meth:`~pharmapick.agents.inference.InferencePolicy.acting_networks`, written by :mod:`pharmapick.export` and
    checked there against the policy's scoring): it runs where the torch planner runs the policy; perception, ranking
    and action mapping are the torch planner's own (only :meth:`score` differs)."""

    def __init__(self, source: PolicySource, directory: Path, threads: int | None = None) -> None:
        self.directory = Path(directory)
        self.threads = int(threads or torch.get_num_threads())
        super().__init__(source, device="cpu", detector_runtime="onnxruntime")

    def _detector_config(self, runtime: str) -> DetectorConfig:
        cfg = super()._detector_config(runtime)
        if cfg.name == "learned":  # the exported weights and their ONNX graph, beside the manifest
            cfg.weights = str(self.directory / DETECTOR_WEIGHTS)
        return cfg

    def _load_policy(self, cfg: dict, state: dict) -> None:
        self.eval_networks = self.source.info["eval_networks"]  # the manifest's: the graph holds those networks
        self.session = ort_session(self.directory / POLICY_ONNX, self.threads)

    def score(self, crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(actions [K, 6], Q [K]) from the ONNX graph."""
        x = np.ascontiguousarray(crops, dtype=np.float32)
        if len(x) == 0:
            return np.zeros((0, 6), np.float32), np.zeros(0, np.float32)
        action, q = self.session.run(None, {"candidates": x})
        return action, q

    def describe(self) -> dict:
        """What this planner is: the torch planner's description with the runtime and the export directory."""
        return {**super().describe(), "runtime": "onnxruntime", "origin": str(self.directory)}

    @classmethod
    def from_directory(cls, directory: str | Path, threads: int | None = None) -> OnnxGraspPlanner:
        """The planner of an export directory, its files checked against the manifest's sha256 first."""
        d = Path(directory)
        path = d / MANIFEST
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: an export directory is made by python -m pharmapick.export")
        try:
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON ({err.msg} at line {err.lineno})") from None
        missing = [k for k in ("files", "config", "eval_networks") if k not in manifest]
        if missing:
            raise ValueError(f"{path} lacks {', '.join(missing)}: not a manifest of python -m pharmapick.export")
        for name, digest in manifest["files"].items():
            f = d / name
            if not f.is_file():
                raise FileNotFoundError(f"{f} (listed in {path}) not found")
            if sha256_of(f) != digest:
                raise ValueError(f"{f} does not match the sha256 in {path}: the export is altered or half-copied")
        info = {k: v for k, v in manifest.items() if k != "config"}
        return cls(PolicySource(manifest["config"], {}, str(d), info), d, threads)
