"""Appearance benchmark: how often a pack's SKU is told right by its look against the tote's manifest, and the cost.

``run(args)`` builds train.py's cell for ``env=SCENE catalogue=generated`` (``--split``; ``--randomization``) and,
for ``--episodes`` fresh scenes of ``--seed``, matches every pack the detections show with at least
``MIN_VISIBLE_PX`` pixels against the manifest (the SKUs the scene's packs are of, as a warehouse system knows a
tote's content) with :class:`~pharmapick.perception.appearance.AppearanceMatcher`. ``--detector oracle`` (the
default) takes the exact boxes and visible faces of the instance segmentation, which isolates the matcher;
``learned`` the shipped class-agnostic detector's boxes and faces (in the tote its own full-picture weights), each
scored against the pack most of its face lies on (``accepted_wrong_merged``: the wrong accepted guesses on
detections under 80% of which is that pack, a box over two packs).

Figures: ``top1`` (the best SKU is the pack's), ``accept_rate`` (guesses clearly better than the other manifest
SKUs), ``accepted_accuracy`` and ``accepted_wrong``, each also by the share of the pack's top face seen
(``by_visible``: < 0.5, 0.5-0.95, >= 0.95 of the face's unoccluded area); ``requests``: for every manifest SKU,
whether :meth:`~pharmapick.perception.appearance.AppearanceMatcher.rank`'s first detection is an accepted guess and
of that SKU; ``match_ms``: per pack, the frame's light estimate included.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from pharmapick.bench.codes import add_coded_scene_arguments, coded_perception_env
from pharmapick.perception.detector.metrics import MIN_VISIBLE_PX
from pharmapick.validation import Allowed, checked

__all__ = ["add_arguments", "check", "run"]

VISIBLE_BINS = ((0.0, 0.5), (0.5, 0.95), (0.95, float("inf")))
"""Shares of a pack's top face seen (its visible pixels over its whole top face's, which side faces can exceed)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the appearance benchmark's options."""
    add_coded_scene_arguments(parser)
    parser.add_argument("--episodes", type=checked(int, Allowed(ge=1)), default=20, help="scenes matched")
    parser.add_argument(
        "--detector", choices=("oracle", "learned"), default="oracle", help="whose boxes (default %(default)s)"
    )


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none)."""
    return None


def _tally() -> dict:
    return {"packs": 0, "top1": 0, "accepted": 0, "accepted_right": 0}


def _rates(t: dict) -> dict:
    n, a = max(t["packs"], 1), max(t["accepted"], 1)
    return {
        "packs": t["packs"],
        "top1": t["top1"] / n,
        "accept_rate": t["accepted"] / n,
        "accepted_accuracy": t["accepted_right"] / a if t["accepted"] else None,
        "accepted_wrong": t["accepted"] - t["accepted_right"],
    }


def run(args: argparse.Namespace) -> dict:
    """Match every visible pack of fresh scenes against their manifest; the figures as a dict."""
    from pharmapick.perception.appearance import AppearanceMatcher
    from pharmapick.perception.detectors import ORACLE_EXACT, Frame, OracleDetector

    env = coded_perception_env(args)
    task = env.base_env.task
    catalogue = task.catalogue
    if args.detector == "learned":
        from pharmapick.perception.detector.model import LearnedDetector, default_weights_for

        detector = LearnedDetector.from_weights(default_weights_for(True, task.scene.layout), n_drugs=1)
    else:
        detector = OracleDetector(error=ORACLE_EXACT)
    whole, bins = _tally(), [_tally() for _ in VISIBLE_BINS]
    requests = {"requests": 0, "accepted": 0, "right": 0, "wrong": 0}
    match_s, matched, detections, merged = 0.0, 0, 0, 0
    try:
        for _ in range(args.episodes):
            td = env.reset()
            frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
            seg, drugs = frame.segmentation, np.asarray(frame.box_drug)
            truth_frame = Frame(frame.rgb, frame.depth, frame.K, frame.T_world_cam, frame.table_height)
            faces = _face_px(task, frame)
            matcher = AppearanceMatcher(catalogue, sorted(set(drugs.tolist())))
            dets = detector(frame if args.detector == "oracle" else truth_frame)
            detections += len(dets)
            masks, slots, purity = [], [], []
            for det in dets:
                mask = seg == det.slot + 1 if det.slot >= 0 else det.visible_mask(*seg.shape)
                on = np.bincount(seg[mask].ravel(), minlength=1) if mask.any() else np.zeros(1, int)
                on[0] = 0
                masks.append(mask)
                slots.append(int(on.argmax()) - 1 if on.max() > 0 else -1)
                purity.append(float(on.max() / max(on.sum(), 1)))
            t0 = time.perf_counter()
            matcher.illuminant(truth_frame, dets, masks)
            results = [matcher.explain(truth_frame, d, m) for d, m in zip(dets, masks, strict=True)]
            match_s += time.perf_counter() - t0
            matched += len(dets)
            for slot, pure, res in zip(slots, purity, results, strict=True):
                if slot < 0 or res is None:
                    continue
                seen = int((seg == slot + 1).sum())
                if seen < MIN_VISIBLE_PX:
                    continue
                right = res.sku == int(drugs[slot])
                share = seen / max(faces[slot], 1.0)
                for t in [whole] + [b for b, (lo, hi) in zip(bins, VISIBLE_BINS, strict=True) if lo <= share < hi]:
                    t["packs"] += 1
                    t["top1"] += right
                    t["accepted"] += res.accepted
                    t["accepted_right"] += res.accepted and right
                merged += int(res.accepted and not right and pure < 0.8)
            for sku in matcher.manifest.tolist():
                ranked = matcher.rank(truth_frame, dets, sku, masks)
                requests["requests"] += 1
                if ranked and matcher.accepted(sku, *ranked[0]):
                    slot = slots[ranked[0][0]]
                    requests["accepted"] += 1
                    ok = slot >= 0 and int(drugs[slot]) == sku
                    requests["right"] += ok
                    requests["wrong"] += not ok
    finally:
        env.close()
    return {
        "scene": args.scene,
        "split": args.split,
        "randomization": args.randomization,
        "detector": args.detector,
        "episodes": args.episodes,
        **_rates(whole),
        "by_visible": {f"{lo}-{hi}": _rates(b) for b, (lo, hi) in zip(bins, VISIBLE_BINS, strict=True)},
        "accepted_wrong_merged": merged,
        "requests": requests,
        "detections": detections,
        "match_ms": 1e3 * match_s / max(matched, 1),
    }


def _face_px(task, frame) -> np.ndarray:
    """The pixels each slot's whole top face covers in the picture (from its pose and size, no occlusion)."""
    from pharmapick.perception.detector.data import top_face_corners

    state = task.box_state()
    corners = top_face_corners(state["pose"], state["size"], frame.K, frame.T_world_cam)
    return np.array([abs(cv2.contourArea(c.astype(np.float32))) for c in corners])
