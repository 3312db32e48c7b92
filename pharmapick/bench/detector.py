"""Learned-detector benchmark: accuracy against the simulator's exact labels and speed per image, one thread.

``run(args)`` renders ``--images`` fresh scenes of ``--scene`` (episodes of ``--seed``; the shipped weights were
trained on seeds 1000-1003 and validated on 2000-2002) and returns ``accuracy`` (visible packs detected with the
right drug and IoU >= 0.5 with the pack's whole top face; a pack is visible with >= 20 unoccluded top-face pixels),
``target_accuracy`` (the same for the requested pack), ``median_iou`` (each visible pack's best IoU with any
detection), ``precision`` (the share of detections that matched a pack), the accuracy on unoccluded (>= 95% of
the top face seen) and on occluded packs, ``mask_iou`` (mean IoU of each found pack's visible-face mask with its
visible top face in camera pixels; ``mask_iou_median``), ``covering_recall`` / ``covering_precision`` (pairs "pack j
lies on pack i" between found packs that :func:`pharmapick.perception.stacking.lying_on` says, against the labels)
and ``images_per_s``, ``p50_ms``, ``p95_ms``: the
detector call alone (network input, forward pass, decoding), timed per image on frames rendered before timing starts.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import torch

from pharmapick.detector_data import CATALOGUES, DATA_SCENES
from pharmapick.perception.config import DetectorConfig
from pharmapick.sim.scenes import SceneConfig
from pharmapick.training.config import RANDOMIZATION_PRESETS, TrainConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the detector benchmark's options (defaults and ranges: the config fields')."""
    parser.add_argument("--scene", **option(SceneConfig, "name", choices=DATA_SCENES, default="clutter"))
    parser.add_argument("--images", type=checked(int, Allowed(ge=1)), default=500, help="scored and timed images")
    parser.add_argument("--warmup", type=checked(int, Allowed(ge=0)), default=10, help="untimed images first")
    parser.add_argument("--weights", **option(DetectorConfig, "weights", type=checked(str, Allowed(path="file"))))
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument(
        "--randomization",
        choices=RANDOMIZATION_PRESETS,
        default="none",
        help="domain randomization of the renders (default %(default)s; the shipped weights trained on standard)",
    )
    parser.add_argument(
        "--catalogue",
        choices=CATALOGUES,
        default="paper",
        help="the packs' catalogue (generated: its train split; heldout: SKUs no detector trained on; default "
        "%(default)s); with class-agnostic weights a pack counts as found without its drug",
    )
    runtime = option(DetectorConfig, "runtime", default="torch", help="the network's runtime")
    parser.add_argument("--runtime", **runtime)
    cells = "a new cell every this many images (default: 50 under randomization, else 0: one cell)"
    parser.add_argument("--cell-every", type=checked(int, Allowed(ge=0)), default=None, help=cells)


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none: each option's own range is checked as it is parsed)."""
    return None


def _score_covers(tally: dict, match, covers, boxes: np.ndarray, visible: np.ndarray) -> None:
    """Add one frame's "pack j lies on pack i" pairs between found packs to ``tally``: true pairs (the labels'
    visible faces inside the whole faces), those perception said (:func:`lying_on`) and the right ones."""
    from pharmapick.perception.stacking import face_mask, true_lying_on

    slot_of = {int(d): int(s) for s, d in zip(match.slots, match.assigned, strict=True) if d >= 0}
    faces = [face_mask(b, visible.shape) for b in boxes]
    found = set(slot_of.values())
    truth = {(j, i) for j, i in true_lying_on(visible, faces) if i in found and j in found}
    said = {(slot_of[j], slot_of[i]) for i, c in enumerate(covers) if i in slot_of for j in c.on if j in slot_of}
    tally["true"] += len(truth)
    tally["found"] += len(truth & said)
    tally["said"] += len(said)
    tally["right"] += len(truth & said)


def run(args: argparse.Namespace) -> dict:
    """Score and time the learned detector on fresh renders; returns the figures as a dict."""
    from pharmapick.detector_data import labelled_frames
    from pharmapick.perception.depth import height_above_table
    from pharmapick.perception.detector.metrics import DetectionScore, match_frame
    from pharmapick.perception.detector.model import LearnedDetector, default_weights_for
    from pharmapick.perception.detectors import Frame
    from pharmapick.perception.stacking import lying_on

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    frames, labels = [], []
    randomization = getattr(args, "randomization", "none")
    cell_every = getattr(args, "cell_every", None)
    cell_every = (0 if randomization == "none" else 50) if cell_every is None else cell_every
    catalogue = getattr(args, "catalogue", "paper")
    if args.weights is None:  # the shipped weights detector=learned uses for this catalogue and scene
        layout = "tote" if args.scene == "tote" else None
        args.weights = str(default_weights_for(catalogue != "paper", layout))
    runtime = getattr(args, "runtime", "torch")
    detector = LearnedDetector.from_weights(args.weights, runtime=runtime)
    frames_of = labelled_frames(args.scene, args.seed, args.warmup + args.images, randomization, cell_every, catalogue)
    for lf in frames_of:
        f = lf.frame  # what the detector may use (no segmentation): rgb, depth and the camera
        frames.append(Frame(rgb=f.rgb, depth=f.depth, K=f.K, T_world_cam=f.T_world_cam, table_height=f.table_height))
        drugs = np.where(lf.drugs >= 0, 0, -1) if detector.agnostic else lf.drugs  # one class: any pack
        labels.append((lf.boxes, drugs, lf.visible_px, lf.target, lf.visible))
    for frame in frames[: args.warmup]:
        detector(frame)
    score = DetectionScore()
    times, cover_times, cover = [], [], {"true": 0, "found": 0, "said": 0, "right": 0}
    for frame, (boxes, drugs, visible_px, target, visible) in zip(
        frames[args.warmup :], labels[args.warmup :], strict=True
    ):
        t0 = time.perf_counter()
        dets = detector(frame)
        times.append(time.perf_counter() - t0)
        match = match_frame(dets, boxes, drugs, visible_px, target, visible=visible)
        score.add(match)
        t0 = time.perf_counter()
        covers = lying_on(dets, height_above_table(frame.depth, frame.table_depth()))
        cover_times.append(time.perf_counter() - t0)
        _score_covers(cover, match, covers, boxes, visible)
    ms = np.array(times) * 1e3
    return {
        **score.summary(),
        "covering_recall": cover["found"] / cover["true"] if cover["true"] else None,
        "covering_precision": cover["right"] / cover["said"] if cover["said"] else None,
        "covering_pairs": cover["true"],
        "covering_ms": 1e3 * float(np.mean(cover_times)) if cover_times else None,
        "images_per_s": len(times) / float(np.sum(times)),
        "p50_ms": float(np.percentile(ms, 50)),
        "p95_ms": float(np.percentile(ms, 95)),
        "threads": torch.get_num_threads(),
        "scene": args.scene,
        "randomization": randomization,
        "cell_every": cell_every,
        "seed": args.seed,
        "catalogue": catalogue,
        "weights": args.weights,
        "runtime": "onnxruntime" if detector.session is not None else "torch",
    }
