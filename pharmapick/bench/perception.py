"""Perception benchmark: detect + boundary candidates + batched critic scoring per 256x256 image, one thread.

``run(args)`` returns ``images_per_s``, ``p50_ms``, ``p95_ms``, ``candidates_per_image`` and ``threads``.
Scenes are synthetic top-down renders (:mod:`pharmapick.perception.synthetic`) with ``--boxes`` drug boxes,
rendered before timing. Actor and critic are passed in by the caller; without them :func:`_default_nets`
builds a small stand-in (to be replaced by the agents' default architecture).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import cv2
import numpy as np
import torch
from torch import nn

from pharmapick.perception.camera import TopDownCamera
from pharmapick.perception.candidates import extract_candidates
from pharmapick.perception.detectors import DepthDetector, Frame, OracleDetector
from pharmapick.perception.selection import score_candidates
from pharmapick.perception.synthetic import default_catalogue, random_scene, render_scene

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the perception benchmark's options."""
    parser.add_argument("--images", type=int, default=300, help="timed images")
    parser.add_argument("--warmup", type=int, default=20, help="untimed images first")
    parser.add_argument("--scenes", type=int, default=50, help="distinct scenes cycled through")
    parser.add_argument("--boxes", type=int, default=4, help="drug boxes per scene")
    parser.add_argument("--detector", choices=["oracle", "depth"], default="oracle")
    parser.add_argument("--crop-size", type=int, default=64)
    parser.add_argument("--spacing-px", type=int, default=10)
    parser.add_argument("--max-candidates", type=int, default=32)
    parser.add_argument("--camera-height", type=float, default=0.5, help="metres above the table")
    parser.add_argument("--seed", type=int, default=0)


class _Encoder(nn.Module):
    """Stand-in conv encoder: 4 x S x S -> 64 features."""

    def __init__(self, crop_size: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(4, 16, 4, stride=4), nn.ReLU(), nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU()
        )
        n = 32 * ((crop_size // 4 + 1) // 2) ** 2
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(n, 64), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x))


class _Critic(nn.Module):
    def __init__(self, crop_size: int):
        super().__init__()
        self.enc = _Encoder(crop_size)
        self.head = nn.Sequential(nn.Linear(64 + 6, 64), nn.ReLU(), nn.Linear(64, 1))

    def forward(self, crops: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.enc(crops), actions], dim=-1))


def _default_nets(crop_size: int) -> tuple[Callable, Callable]:
    """FALLBACK stand-in actor/critic until the agents' default networks exist (not the paper's nets)."""
    actor = nn.Sequential(_Encoder(crop_size), nn.Linear(64, 6), nn.Tanh()).eval()
    return actor, _Critic(crop_size).eval()


def run(args: argparse.Namespace, actor: Callable | None = None, critic: Callable | None = None) -> dict:
    """Time detect + candidates + batched scoring per image; returns the figures as a dict."""
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    if actor is None or critic is None:
        actor, critic = _default_nets(args.crop_size)
    catalogue = default_catalogue()
    camera = TopDownCamera(cam_z=args.camera_height)
    rng = np.random.default_rng(args.seed)
    frames = []
    for i in range(args.scenes):
        boxes = random_scene(rng, catalogue, args.boxes)
        frames.append(Frame.from_mapping(render_scene(boxes, catalogue, camera, target_slot=i % len(boxes))))
    targets = [int(f.box_drug[i % len(f.box_drug)]) for i, f in enumerate(frames)]
    tables = [f.table_depth() for f in frames]  # camera geometry is fixed: computed once, as the transform caches
    detector = OracleDetector(seed=args.seed) if args.detector == "oracle" else DepthDetector(catalogue)

    def one(i: int) -> int:
        j = i % len(frames)
        frame = frames[j]
        dets = [d for d in detector(frame) if d.drug == targets[j]]
        if not dets:
            return 0
        target = max(dets, key=lambda d: d.confidence)
        c = extract_candidates(
            frame.rgb,
            frame.depth,
            target.box,
            spacing_px=args.spacing_px,
            crop_size=args.crop_size,
            table_depth=tables[j],
            max_candidates=args.max_candidates,
        )
        if len(c):
            crops = torch.from_numpy(c.crops)
            score_candidates(actor, critic, crops, torch.ones(len(c), dtype=torch.bool))
        return len(c)

    for i in range(args.warmup):
        one(i)
    times, counts = [], []
    start = time.perf_counter()
    for i in range(args.images):
        t0 = time.perf_counter()
        counts.append(one(i))
        times.append(time.perf_counter() - t0)
    total = time.perf_counter() - start
    ms = np.array(times) * 1e3
    return {
        "images_per_s": args.images / total,
        "p50_ms": float(np.percentile(ms, 50)),
        "p95_ms": float(np.percentile(ms, 95)),
        "candidates_per_image": float(np.mean(counts)),
        "threads": torch.get_num_threads(),
        "detector": args.detector,
        "crop_size": args.crop_size,
        "images": args.images,
    }
