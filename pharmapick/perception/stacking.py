"""What lies on what in a pile of packs, from perception alone: the detections' whole top faces, their visible parts
and the depth.

A detector that gives each pack's *whole* top face (its box, also where it runs under another pack) and the *visible*
part of it (``visible_mask``, the learned detector's :class:`~pharmapick.perception.detector.model.LearnedDetection`)
says where a pack is hidden: the whole face less the visible part. Another pack seen there, higher than the hidden
pack's visible face, lies on it (:func:`lying_on`). That is what a piece-picker needs before it pulls a pack: which
packs must be moved aside first, and how much of the face is free (:attr:`Cover.hidden_share`).

``python -m pharmapick.bench detector`` scores it against the simulator's truth (``covering_recall`` and
``covering_precision``: pairs "j lies on i" between found packs, the truth from the labels' visible faces inside
each pack's whole face, :func:`true_lying_on`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.detectors import Detection

__all__ = ["MIN_COVER_PX", "Cover", "face_mask", "lying_on", "true_lying_on"]

MIN_COVER_PX = 12
"""Fewest camera pixels of another pack seen inside a pack's hidden face for it to count as lying on it (a few
cells of the learned detector's output: less is the masks' edge, not a pack)."""
MIN_STEP_M = 0.003
"""The covering pack's seen face must be at least this much higher than the covered pack's (m): a neighbour at the
same height beside a pack is not on it."""


@dataclass(frozen=True)
class Cover:
    """One detection's cover: ``on`` the indices of the detections that lie on it (highest first), and
    ``hidden_share`` the share of its whole top face not seen (0: nothing on it)."""

    on: tuple[int, ...]
    hidden_share: float


def face_mask(box: Sequence[float], shape: tuple[int, int]) -> np.ndarray:
    """A whole top face (a rotated box ``cx, cy, w, h, theta``, picture pixels) as a bool mask [H, W]; an empty box
    (a label's padding) covers nothing."""
    mask = np.zeros(shape, np.uint8)
    cx, cy, w, h, theta = (float(v) for v in box[:5])
    if w > 0 and h > 0:
        corners = cv2.boxPoints(((cx, cy), (w, h), float(np.degrees(theta))))
        cv2.fillPoly(mask, [np.rint(corners * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _visible(det: Detection, shape: tuple[int, int]) -> np.ndarray | None:
    own = getattr(det, "visible_mask", None)
    if callable(own):
        own = own(*shape)
    return None if own is None else np.asarray(own, bool)


def lying_on(dets: Sequence[Detection], height: np.ndarray | None, shape: tuple[int, int] | None = None) -> list[Cover]:
    """Per detection, what lies on it (:class:`Cover`), from the detections' whole faces and visible masks and the
    height above the table ``height`` [H, W] (m; None: any pack seen inside another's hidden face lies on it).
    Detections without a visible mask are taken as wholly seen (nothing known to lie on them)."""
    if shape is None:
        if height is None:
            raise ValueError("lying_on needs the frame's shape or its height map")
        shape = height.shape[:2]
    seen = [_visible(d, shape) for d in dets]
    owner = np.zeros(shape, np.int32)  # 1 + the detection seen at each pixel (the later one where masks overlap)
    for j, mask in enumerate(seen):
        if mask is not None:
            owner[mask] = j + 1
    out = []
    for i, det in enumerate(dets):
        if seen[i] is None:
            out.append(Cover((), 0.0))
            continue
        face = face_mask(det.box, shape)
        hidden = face & ~seen[i]
        counts = np.bincount(owner[hidden], minlength=len(dets) + 1)[1:]
        level = float(np.median(height[seen[i]])) if height is not None and seen[i].any() else None
        on = []
        for j in np.flatnonzero(counts >= MIN_COVER_PX):
            if j == i:
                continue
            top = float(np.median(height[hidden & (owner == j + 1)])) if height is not None else 0.0
            if level is not None and top < level + MIN_STEP_M:
                continue
            on.append((-top, -int(counts[j]), int(j)))
        out.append(Cover(tuple(j for *_, j in sorted(on)), float(hidden.sum()) / max(1, int(face.sum()))))
    return out


def true_lying_on(visible: np.ndarray, faces: Sequence[np.ndarray], min_px: int = MIN_COVER_PX) -> set[tuple[int, int]]:
    """The simulator's truth as pairs (j, i), "slot j lies on slot i": slot j's visible face (``visible`` [H, W],
    slot + 1 per pixel) covers at least ``min_px`` pixels of slot i's whole top face (``faces[i]`` [H, W] bool)."""
    pairs = set()
    for i, face in enumerate(faces):
        counts = np.bincount(visible[face].ravel(), minlength=len(faces) + 1)
        for j in np.flatnonzero(counts[1:] >= min_px):
            if j != i:
                pairs.add((int(j), i))
    return pairs
