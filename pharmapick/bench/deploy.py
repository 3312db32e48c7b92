"""Deployment latency: one ``GraspPlanner.plan`` call at 256 x 256 on one core, torch against onnxruntime.

``run(args)`` renders ``--frames`` frames of the policy's own cell first (the simulator is not timed), then calls
``plan`` on each frame ``--repeats`` times per runtime after ``--warmup`` untimed calls, with one thread (torch
``set_num_threads(1)``, onnxruntime one intra-op thread). It reports, per runtime, ``p50_ms``, ``p95_ms`` and the
median of each part of a call (perception: detection and candidate regions; policy: actor and critic over every
candidate; mapping), and whether the two runtimes chose the same candidate on every frame. The ONNX files come
from ``--export DIR`` or are exported into a temporary directory first.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch

from pharmapick.validation import Allowed, checked

__all__ = ["add_arguments", "check", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the deployment benchmark's options."""
    count = checked(int, Allowed(ge=1))
    parser.add_argument("--frames", type=count, default=50, help="distinct rendered frames")
    parser.add_argument("--repeats", type=count, default=4, help="timed calls per frame and runtime")
    parser.add_argument("--warmup", type=checked(int, Allowed(ge=0)), default=10, help="untimed calls first")
    parser.add_argument("--seed", type=checked(int, Allowed(ge=0)), default=9_100_000, help="first frame's seed")
    parser.add_argument("--pack", default=None, help="a policy pack (default: the shipped one)")
    parser.add_argument("--checkpoint", default=None, help="a training checkpoint instead of a pack")
    parser.add_argument("--export", default=None, help="an export directory (default: exported now)")


def check(args: argparse.Namespace) -> str | None:
    """--pack and --checkpoint exclude each other."""
    if args.pack and args.checkpoint:
        return "--pack and --checkpoint exclude each other"
    return None


def _plan(planner, frame, drug: str):
    return planner.plan(frame.rgb, frame.depth, frame.K, frame.T_world_cam, drug, table_height=frame.table_height)


def _time(planner, frames: list[tuple], repeats: int, warmup: int) -> tuple[dict, list[int]]:
    for i in range(warmup):
        _plan(planner, *frames[i % len(frames)])
    total, parts, chosen = [], {"perception": [], "policy": [], "mapping": []}, []
    for f in frames:
        for r in range(repeats):
            t = time.perf_counter()
            plan = _plan(planner, *f)
            total.append(1e3 * (time.perf_counter() - t))
            for k in parts:
                if k in plan.ms:
                    parts[k].append(plan.ms[k])
            if r == 0:
                chosen.append(plan.best.candidate if plan.best else -1)
    out = {
        "p50_ms": round(float(np.percentile(total, 50)), 2),
        "p95_ms": round(float(np.percentile(total, 95)), 2),
        "calls": len(total),
        **{f"{k}_p50_ms": round(float(np.median(v)), 2) for k, v in parts.items() if v},
    }
    return out, chosen


def run(args: argparse.Namespace) -> dict:
    """Time both runtimes on the same frames (one thread); see the module docstring."""
    from pharmapick.deploy.frames import render_frames
    from pharmapick.deploy.planner import GraspPlanner, OnnxGraspPlanner
    from pharmapick.export import export

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch_planner = (
            GraspPlanner.from_checkpoint(args.checkpoint, detector_runtime="torch")
            if args.checkpoint
            else GraspPlanner.from_pretrained(args.pack, detector_runtime="torch")
        )
        frames = render_frames(torch_planner.source.config, args.frames, args.seed)
        with tempfile.TemporaryDirectory() as tmp:
            directory = args.export
            if directory is None:
                directory = tmp
                export(args.checkpoint or args.pack or torch_planner.source.origin, directory)
            onnx_planner = OnnxGraspPlanner.from_directory(directory, threads=1)
            result_torch, chosen_torch = _time(torch_planner, frames, args.repeats, args.warmup)
            result_onnx, chosen_onnx = _time(onnx_planner, frames, args.repeats, args.warmup)
    finally:
        torch.set_num_threads(threads)
    h, w = torch_planner.image_size
    return {
        "image": f"{h}x{w}",
        "frames": len(frames),
        "threads": 1,
        "algo": torch_planner.algo,
        "detector": torch_planner.detector_name,
        "torch": result_torch,
        "onnxruntime": result_onnx,
        "same_choice": sum(a == b for a, b in zip(chosen_torch, chosen_onnx, strict=True)),
        "faster": "onnxruntime" if result_onnx["p95_ms"] <= result_torch["p95_ms"] else "torch",
    }
