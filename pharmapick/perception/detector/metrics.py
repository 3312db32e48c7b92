"""How well detections match the true packs of a frame: the learned detector's accuracy figures.

A pack is *visible* with at least ``MIN_VISIBLE_PX`` unoccluded top-face pixels. Detections are matched to visible
packs one to one, greedily by rotated-box IoU, only where the drug is right and the IoU is >= 0.5 (the usual
per-class detection matching). Per frame :func:`match_frame` reports, for every visible pack, whether it was
found (right drug, IoU >= 0.5) and its best IoU with any detection, and, given the true visible faces, the IoU of
each found pack's visible-face mask (the detection's ``visible_mask``) with the pack's visible top face in camera
pixels; :class:`DetectionScore` sums frames up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pharmapick.perception.detectors import Detection
from pharmapick.perception.grasp_metrics import rect_iou

__all__ = ["IOU_THRESHOLD", "MIN_VISIBLE_PX", "DetectionScore", "FrameMatch", "match_frame"]

IOU_THRESHOLD = 0.5
MIN_VISIBLE_PX = 20
"""A pack counts as visible with at least this many unoccluded top-face pixels (the oracle's min_area_px)."""


@dataclass
class FrameMatch:
    """One frame's packs against its detections."""

    slots: np.ndarray  # visible slots
    found: np.ndarray  # bool per visible slot: right drug and IoU >= 0.5
    best_iou: np.ndarray  # best IoU with any detection per visible slot
    visible_fraction: np.ndarray  # unoccluded share of each visible slot's top face
    target_found: bool | None  # the requested slot found (None: it is not visible)
    target_fraction: float | None  # unoccluded share of the requested slot's top face (None: not visible)
    unmatched: int  # detections matched to no pack (false positives)
    mask_iou: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per found pack: visible-face mask IoU
    assigned: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # per visible slot: its detection, -1


def match_frame(
    detections: Sequence[Detection],
    boxes: np.ndarray,
    drugs: np.ndarray,
    visible_px: np.ndarray,
    target: int | None = None,
    min_visible_px: int = MIN_VISIBLE_PX,
    visible: np.ndarray | None = None,
) -> FrameMatch:
    """Match ``detections`` to the true packs (whole top-face ``boxes`` [N, 5], ``drugs`` [N], ``visible_px`` [N]);
    ``visible`` [H, W] (slot + 1 of the visible top face at each camera pixel, 0 none): also score the found packs'
    visible-face masks (detections without ``visible_mask`` score 0)."""
    slots = np.flatnonzero((np.asarray(drugs) >= 0) & (np.asarray(visible_px) >= min_visible_px))
    iou = np.array([[rect_iou(boxes[s], d.box) for d in detections] for s in slots]).reshape(len(slots), -1)
    same = np.array([[d.drug == drugs[s] for d in detections] for s in slots], bool).reshape(iou.shape)
    found = np.zeros(len(slots), bool)
    used = np.zeros(len(detections), bool)
    assigned = np.full(len(slots), -1, np.int64)
    ok = same & (iou >= IOU_THRESHOLD)
    mask_iou = []
    for flat in np.argsort(-np.where(ok, iou, -1.0), axis=None):
        i, j = np.unravel_index(flat, iou.shape)
        if not ok[i, j]:
            break
        if not found[i] and not used[j]:
            found[i] = used[j] = True
            assigned[i] = j
            if visible is not None:
                mask_iou.append(_mask_iou(detections[j], visible == slots[i] + 1))
    area = np.array([boxes[s][2] * boxes[s][3] for s in slots], np.float64)
    target_found = target_fraction = None
    fraction = np.asarray(visible_px)[slots] / np.maximum(area, 1e-6)
    if target is not None and target in slots:
        k = list(slots).index(target)
        target_found, target_fraction = bool(found[k]), float(fraction[k])
    return FrameMatch(
        slots=slots,
        found=found,
        best_iou=iou.max(1) if iou.shape[1] else np.zeros(len(slots)),
        visible_fraction=fraction,
        target_found=target_found,
        target_fraction=target_fraction,
        unmatched=int((~used).sum()),
        mask_iou=np.asarray(mask_iou, np.float64),
        assigned=assigned,
    )


def _mask_iou(detection: Detection, face: np.ndarray) -> float:
    """IoU of a detection's visible-face mask with the true visible face ``face`` [H, W] bool (0 without a mask)."""
    own = getattr(detection, "visible_mask", None)
    if not callable(own):
        return 0.0
    mask = np.asarray(own(*face.shape), bool)
    union = int((mask | face).sum())
    return float((mask & face).sum() / union) if union else 0.0


@dataclass
class DetectionScore:
    """Accumulated :class:`FrameMatch` figures over many frames."""

    matches: list[FrameMatch] = field(default_factory=list)

    def add(self, m: FrameMatch) -> None:
        """Count one frame."""
        self.matches.append(m)

    def summary(self) -> dict:
        """accuracy, target_accuracy, median_iou, precision, both accuracies on unoccluded packs (>= 95% of the top
        face seen) apart, and the found packs' visible-face mask IoU (mean and median; None where frames were
        matched without their visible faces)."""
        found = np.concatenate([m.found for m in self.matches]) if self.matches else np.zeros(0, bool)
        iou = np.concatenate([m.best_iou for m in self.matches]) if self.matches else np.zeros(0)
        frac = np.concatenate([m.visible_fraction for m in self.matches]) if self.matches else np.zeros(0)
        targets = [m.target_found for m in self.matches if m.target_found is not None]
        whole_targets = [
            m.target_found for m in self.matches if m.target_found is not None and m.target_fraction >= 0.95
        ]
        detections = int(found.sum()) + sum(m.unmatched for m in self.matches)
        whole = frac >= 0.95
        masks = np.concatenate([m.mask_iou for m in self.matches]) if self.matches else np.zeros(0)

        def mean(a) -> float | None:
            return float(np.mean(a)) if len(a) else None

        return {
            "accuracy": mean(found),
            "target_accuracy": mean(targets),
            "median_iou": float(np.median(iou)) if len(iou) else None,
            "precision": float(found.sum() / detections) if detections else None,
            "target_accuracy_unoccluded": mean(whole_targets),
            "accuracy_unoccluded": mean(found[whole]),
            "accuracy_occluded": mean(found[~whole]),
            "mask_iou": mean(masks),
            "mask_iou_median": float(np.median(masks)) if len(masks) else None,
            "images": len(self.matches),
            "visible_packs": int(len(found)),
            "occluded_packs": int((~whole).sum()),
            "occluded_targets": len(targets) - len(whole_targets),
        }
