"""Printed-code benchmark: how often each pack's GS1 DataMatrix reads from rendered pixels, and what a read costs.

``run(args)`` builds train.py's cell for ``env=SCENE catalogue=generated`` (``--split``; ``--randomization``) and,
for ``--episodes`` fresh scenes of ``--seed``, reads the code of every pack the exact oracle boxes (the instance
segmentation) show with at least ``MIN_VISIBLE_PX`` pixels, as perception reads it
(:class:`~pharmapick.perception.codes.CodeIdentifier`: a located spot in a binned window, then full resolution),
and scans every pack's bottom face as the interlock's scanner does (the pack alone in view). Figures: ``read_rate``
(reads that give the printed code), ``misreads`` (reads that give another code: must be 0), ``read_ms`` (per pack),
and the same for the scanner; reads of packs with >= 95% of their top face seen are also given apart.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from pharmapick.perception.detector.metrics import MIN_VISIBLE_PX
from pharmapick.sim.stock import SPLITS
from pharmapick.training.config import RANDOMIZATION_PRESETS, TrainConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the code benchmark's options."""
    parser.add_argument("--scene", choices=("multi_drug", "clutter", "tote"), default="tote", help="env group option")
    parser.add_argument("--split", choices=SPLITS, default="heldout", help="catalogue.split (default %(default)s)")
    parser.add_argument("--episodes", type=checked(int, Allowed(ge=1)), default=20, help="scenes read")
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument("--randomization", choices=RANDOMIZATION_PRESETS, default="standard")


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none)."""
    return None


def run(args: argparse.Namespace) -> dict:
    """Read every visible pack's code in fresh scenes; the figures as a dict."""
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.perception.detectors import ORACLE_EXACT, Frame, OracleDetector
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    cfg = compose_config(
        [
            f"env={args.scene}",
            "catalogue=generated",
            f"catalogue.split={args.split}",
            f"randomization={args.randomization}",
            "detector=oracle",
        ]
    )
    env = make_perception_env(seed=args.seed, perception=cfg.perception, base_env=make_base_env(cfg, args.seed))
    task, ident = env.base_env.task, env.transform[0].identify
    oracle = OracleDetector(error=ORACLE_EXACT)
    reads = right = wrong = whole = whole_right = scans = scans_right = scans_wrong = 0
    read_s = scan_s = 0.0
    try:
        for _ in range(args.episodes):
            td = env.reset()
            frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
            shape = frame.depth.shape[:2]
            seg = frame.segmentation
            ident(frame, [], 0)  # sets the code's size on the sensor from this frame's depth
            for det in oracle(frame):
                seen = int((seg == det.slot + 1).sum())
                if seen < MIN_VISIBLE_PX:
                    continue
                truth = task.stock.pack_code(det.slot)
                t0 = time.perf_counter()
                code = ident.read(det, shape, seg == det.slot + 1)
                read_s += time.perf_counter() - t0
                reads += 1
                right += code == truth
                wrong += code is not None and code != truth
                full = seen >= 0.95 * _face_px(task, det.slot, frame)
                whole += full
                whole_right += full and code == truth
                t0 = time.perf_counter()
                scanned = task.stock.scan_held(det.slot)
                scan_s += time.perf_counter() - t0
                scans += 1
                scans_right += scanned == truth
                scans_wrong += scanned is not None and scanned != truth
    finally:
        env.close()
    return {
        "scene": args.scene,
        "split": args.split,
        "randomization": args.randomization,
        "episodes": args.episodes,
        "packs_read": reads,
        "read_rate": right / max(reads, 1),
        "misreads": wrong,
        "read_rate_whole_face": whole_right / max(whole, 1),
        "whole_face_packs": whole,
        "read_ms": 1e3 * read_s / max(reads, 1),
        "code_scale": task.stock.code_scale,
        "scanner_rate": scans_right / max(scans, 1),
        "scanner_misreads": scans_wrong,
        "scan_ms": 1e3 * scan_s / max(scans, 1),
    }


def _face_px(task, slot: int, frame) -> float:
    """The pixels the slot's whole top face covers in the picture (from its pose and size, no occlusion)."""
    from pharmapick.perception.detector.data import top_face_corners

    state = task.box_state()
    corners = top_face_corners(
        state["pose"][slot : slot + 1], state["size"][slot : slot + 1], frame.K, frame.T_world_cam
    )
    return float(abs(cv2.contourArea(corners[0].astype(np.float32))))
