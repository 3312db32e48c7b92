"""Drug-box detectors: rotated boxes (cx, cy, w, h, theta) with a believed drug identity and a confidence.

Two detectors share the :class:`Detection` output and the ``detector(frame)`` call:

* :class:`OracleDetector` reads the simulator's instance segmentation (``minAreaRect`` on each instance mask)
  and perturbs it with an :class:`OracleErrorModel` (centre jitter, scale and angle error, misses) standing in
  for the paper's YOLOv3 box error.
* :class:`DepthDetector` uses no simulator state: table-plane subtraction on the depth image, a height
  threshold, connected components, ``minAreaRect`` per blob, and drug identity by matching the blob's median
  top-face colour, its footprint in metres and its height against a catalogue of :class:`DrugDescriptor`.

Box convention: OpenCV ``boxPoints`` orientation -- ``theta`` (radians) is the direction of the ``w`` side,
measured from ``+u`` towards ``+v`` (image down). Detections are canonicalised to ``w >= h`` and
``theta in [-pi/2, pi/2)``, so ``theta`` is the orientation of the long side.

Known failure modes of :class:`DepthDetector`:

* Touching or overlapping boxes merge into one blob: one rectangle covers both, its size matches no catalogue
  entry and identity confidence drops (tested in ``tests/perception/test_detectors.py``).
* Stacks: only the top box is seen and its measured height is the stack height, so the size term penalises it.
* Boxes thinner than ``min_height_m`` (flat blisters) vanish into the table; boxes cut by the image border
  get a truncated rectangle.
* A tilted camera sees box side faces, which widen the blob; the simulation camera is top-down.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.camera import table_depth_map
from pharmapick.perception.depth import as_depth_2d, estimate_table_depth, height_above_table
from pharmapick.validation import setting

__all__ = [
    "DETECTION_DIM",
    "LEARNED_RUNTIMES",
    "DepthDetector",
    "Detection",
    "DrugDescriptor",
    "Frame",
    "ORACLE_EXACT",
    "OracleDetector",
    "OracleErrorModel",
    "canonical_box",
]

DETECTION_DIM = 8  # cx, cy, w, h, theta, drug, confidence, slot
LEARNED_RUNTIMES = ("auto", "torch", "onnxruntime")
"""How the learned detector (:mod:`pharmapick.perception.detector.model`) runs its network: ``torch`` (the fused
channels-last network), ``onnxruntime`` (the ONNX export beside the weights, made by
``python -m pharmapick.perception.detector.export``; ~1.3x faster on one thread) or ``auto`` (onnxruntime where an
export of exactly these weights is there, torch otherwise)."""


def canonical_box(cx: float, cy: float, w: float, h: float, theta: float) -> tuple[float, ...]:
    """Same rectangle with ``w >= h`` and ``theta`` wrapped to ``[-pi/2, pi/2)``."""
    if w < h:
        w, h, theta = h, w, theta + np.pi / 2
    theta = (theta + np.pi / 2) % np.pi - np.pi / 2
    return float(cx), float(cy), float(w), float(h), float(theta)


@dataclass(frozen=True)
class Detection:
    """One detected drug box in image coordinates (pixels, radians)."""

    cx: float
    cy: float
    w: float
    h: float
    theta: float
    drug: int = -1  # catalogue index believed, -1 unknown
    confidence: float = 1.0
    slot: int = -1  # box slot when known (oracle), -1 otherwise

    @property
    def box(self) -> np.ndarray:
        """The rotated box (cx, cy, w, h, theta) as float32 [5]."""
        return np.array([self.cx, self.cy, self.w, self.h, self.theta], dtype=np.float32)

    def to_array(self) -> np.ndarray:
        """Pack as float32 [8]: cx, cy, w, h, theta, drug, confidence, slot."""
        return np.array(
            [self.cx, self.cy, self.w, self.h, self.theta, self.drug, self.confidence, self.slot], np.float32
        )

    @classmethod
    def from_array(cls, a: Sequence[float]) -> Detection:
        """Inverse of :meth:`to_array`."""
        return cls(*map(float, a[:5]), drug=int(a[5]), confidence=float(a[6]), slot=int(a[7]))


@dataclass(frozen=True)
class DrugDescriptor:
    """What a drug box looks like: dominant top-face colour (RGB in [0, 1]) and full size in metres."""

    rgb: tuple[float, float, float]
    size: tuple[float, float, float]  # x-length, y-width, z-height
    name: str = ""


@dataclass
class Frame:
    """One camera frame with what a detector may use; built from an observation with :meth:`from_mapping`."""

    rgb: np.ndarray  # uint8 [H, W, 3]
    depth: np.ndarray  # float32 [H, W]
    K: np.ndarray | None = None
    T_world_cam: np.ndarray | None = None
    table_height: float | None = None
    segmentation: np.ndarray | None = None  # int [H, W], 0 background, i+1 slot i
    box_drug: np.ndarray | None = None  # int [N_slots]

    @classmethod
    def from_mapping(cls, obs: Mapping[str, object]) -> Frame:
        """Build from numpy arrays or tensors under the simulation's observation keys."""

        def get(key: str) -> np.ndarray | None:
            x = obs.get(key)
            if x is None:
                return None
            return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)

        seg = get("segmentation")
        th = get("table_height")
        return cls(
            rgb=get("rgb"),
            depth=as_depth_2d(get("depth")),
            K=get("intrinsics"),
            T_world_cam=get("extrinsics"),
            table_height=None if th is None else float(np.ravel(th)[0]),
            segmentation=None if seg is None else seg.reshape(seg.shape[:2]),
            box_drug=get("box_drug"),
        )

    def table_depth(self) -> np.ndarray | None:
        """Table z-depth map: from geometry when K, T and table height are known, else fitted to the depth."""
        if self.K is not None and self.T_world_cam is not None and self.table_height is not None:
            return table_depth_map(self.K, self.T_world_cam, self.table_height, self.depth.shape)
        return estimate_table_depth(self.depth)


def _rect_from_points(points: np.ndarray, pad: float) -> tuple[float, ...]:
    """Canonical minimum-area rectangle around pixel centres, each side grown by ``pad`` pixels in total.

    The hull of the pixel centres of a shape rendered by pixel-centre sampling is up to ~1 px smaller than the
    shape; ``cv2.fillPoly`` (the synthetic scenes) covers boundary pixels and needs no pad.
    """
    (cx, cy), (w, h), ang = cv2.minAreaRect(points)
    return canonical_box(cx, cy, w + pad, h + pad, np.deg2rad(ang))


@dataclass(kw_only=True)
class OracleErrorModel:
    """Gaussian detection error standing in for a learned detector's box error (the paper's YOLOv3 boxes).

    Keyword-only, so a config can extend it with leading fields of its own (``DetectorConfig`` in
    ``envs/stack.py`` adds the detector's ``name``): these defaults live here only.
    """

    centre_px: float = setting(1.5, ge=0)
    """Oracle error model: centre jitter (pixels, std per axis)."""
    scale: float = setting(0.05, ge=0)
    """Oracle error model: relative size error of w and h (std)."""
    angle_deg: float = setting(2.0, ge=0)
    """Oracle error model: angle error (degrees, std)."""
    miss_prob: float = setting(0.02, ge=0, le=1)
    """Oracle error model: probability that a box is not detected at all."""


ORACLE_EXACT = OracleErrorModel(centre_px=0.0, scale=0.0, angle_deg=0.0, miss_prob=0.0)


class OracleDetector:
    """Rotated boxes from the instance segmentation with a seeded error model.

    Its error draws come from ``seed`` only: :meth:`seed_episode` restarts them for an episode index, so an
    episode's detections depend on (seed, episode) alone and a resumed run sees what an uninterrupted one saw.
    """

    def __init__(
        self,
        error: OracleErrorModel | None = None,
        seed: int | None = 0,
        min_area_px: int = 20,
        size_pad_px: float = 0.0,
    ):
        self.error = OracleErrorModel() if error is None else error
        self.size_pad_px = size_pad_px
        self.min_area_px = min_area_px
        self.seed = int(np.random.SeedSequence().entropy) if seed is None else int(seed)
        self.rng = np.random.default_rng(self.seed)

    def seed_episode(self, episode: int) -> None:
        """Restart the error model's draws for episode index `episode` (derived from this detector's seed)."""
        self.rng = np.random.default_rng([self.seed, episode])

    def detect_segmentation(self, segmentation: np.ndarray, box_drug: np.ndarray | None = None) -> list[Detection]:
        """Detect every instance (id > 0) of an int segmentation [H, W] or [H, W, 1]."""
        seg = np.asarray(segmentation)
        seg = seg.reshape(seg.shape[:2])
        counts = np.bincount(seg.ravel().clip(0), minlength=1)
        out: list[Detection] = []
        e = self.error
        for inst in np.flatnonzero(counts >= self.min_area_px):
            if inst == 0 or (e.miss_prob > 0 and self.rng.random() < e.miss_prob):
                continue
            pts = cv2.findNonZero((seg == inst).view(np.uint8))
            cx, cy, w, h, th = _rect_from_points(pts, self.size_pad_px)
            jitter = self.rng.normal(0.0, 1.0, 5) * (
                e.centre_px,
                e.centre_px,
                e.scale,
                e.scale,
                np.deg2rad(e.angle_deg),
            )
            box = canonical_box(
                cx + jitter[0], cy + jitter[1], w * (1 + jitter[2]), h * (1 + jitter[3]), th + jitter[4]
            )
            slot = int(inst) - 1
            drug = int(box_drug[slot]) if box_drug is not None and slot < len(box_drug) else -1
            out.append(Detection(*box, drug=drug, confidence=1.0, slot=slot))
        return out

    def __call__(self, frame: Frame) -> list[Detection]:
        """Detect from a frame; needs ``frame.segmentation``."""
        if frame.segmentation is None:
            raise ValueError("OracleDetector needs the 'segmentation' observation; use DepthDetector without it")
        return self.detect_segmentation(frame.segmentation, frame.box_drug)


class DepthDetector:
    """Boxes from depth alone (table subtraction + minAreaRect), identity from colour and size matching."""

    def __init__(
        self,
        catalogue: Sequence[DrugDescriptor],
        *,
        min_height_m: float = 0.004,
        min_area_px: int = 40,
        colour_weight: float = 1.0,
        size_weight: float = 1.0,
        temperature: float = 0.05,
        erode_px: int = 2,
        size_pad_px: float = 0.0,
        table_from: str = "depth",
    ):
        if table_from not in ("depth", "geometry"):
            raise ValueError(
                f"table_from must be 'depth' (plane fit) or 'geometry' (K, T, table_height), got {table_from!r}"
            )
        self.table_from = table_from
        self.size_pad_px = size_pad_px
        self.catalogue = list(catalogue)
        self.min_height_m = min_height_m
        self.min_area_px = min_area_px
        self.colour_weight = colour_weight
        self.size_weight = size_weight
        self.temperature = temperature
        self._kernel = np.ones((2 * erode_px + 1, 2 * erode_px + 1), np.uint8) if erode_px > 0 else None
        self._rgb = np.array([d.rgb for d in self.catalogue], np.float64).reshape(-1, 3)
        sizes = np.array([d.size for d in self.catalogue], np.float64).reshape(-1, 3)
        self._sizes = np.concatenate([np.sort(sizes[:, :2], axis=1)[:, ::-1], sizes[:, 2:]], axis=1)

    def identify(self, rgb: np.ndarray, size_m: np.ndarray | None) -> tuple[int, float]:
        """Catalogue index and softmax confidence for a colour [3] in [0, 1], size (long, short, height)."""
        if not self.catalogue:
            return -1, 0.0
        cost = self.colour_weight * np.linalg.norm(self._rgb - rgb, axis=1)
        if size_m is not None:
            rel = np.abs(self._sizes - size_m) / np.maximum(self._sizes, 1e-6)
            valid = np.isfinite(size_m)
            cost = cost + self.size_weight * rel[:, valid].mean(axis=1)
        logits = -cost / self.temperature
        p = np.exp(logits - logits.max())
        p /= p.sum()
        best = int(np.argmax(p))
        return best, float(p[best])

    def detect_depth(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        K: np.ndarray | None = None,
        table_depth: np.ndarray | None = None,
    ) -> list[Detection]:
        """Detect boxes in one rgb [H, W, 3] uint8 + depth [H, W(, 1)] frame."""
        d = as_depth_2d(depth)
        if table_depth is None:
            table_depth = estimate_table_depth(d)
            if table_depth is None:
                return []
        height = height_above_table(d, table_depth)
        mask = (height > self.min_height_m).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        out: list[Detection] = []
        for i in range(1, n):
            x, y, bw, bh, area = stats[i]
            if area < self.min_area_px:
                continue
            sub = (labels[y : y + bh, x : x + bw] == i).astype(np.uint8)
            pts = cv2.findNonZero(sub) + np.array([x, y], np.int32)
            cx, cy, w, h, th = _rect_from_points(pts, self.size_pad_px)
            inner = cv2.erode(sub, self._kernel) if self._kernel is not None else sub
            if not inner.any():
                inner = sub
            sel = inner.astype(bool)
            colour = np.median(rgb[y : y + bh, x : x + bw][sel], axis=0) / 255.0
            top_h = float(np.median(height[y : y + bh, x : x + bw][sel]))
            size = None
            if K is not None:
                z_top = float(np.median(d[y : y + bh, x : x + bw][sel]))
                m_per_px = z_top / float(K[0, 0])
                size = np.array([w * m_per_px, h * m_per_px, top_h])
            drug, conf = self.identify(colour, size)
            out.append(Detection(cx, cy, w, h, th, drug=drug, confidence=conf))
        return out

    def __call__(self, frame: Frame) -> list[Detection]:
        """Detect from a frame: rgb, depth, K for metric sizes; the table from the depth image or the geometry."""
        table = frame.table_depth() if self.table_from == "geometry" else None
        return self.detect_depth(frame.rgb, frame.depth, frame.K, table)
