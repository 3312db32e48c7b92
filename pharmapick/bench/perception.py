"""Perception benchmark: detect + boundary candidates + batched actor/critic scoring per 256x256 image, one thread.

``run(args)`` returns ``images_per_s``, ``p50_ms``, ``p95_ms``, ``candidates_per_image`` and ``threads``.
Frames are real PharmacyPick renders (RGB-D + segmentation for the oracle), captured before timing; the
networks are the default self_ddpg actor and critic (:mod:`pharmapick.agents`), scoring every candidate in one
batched forward pass that encodes each crop once, exactly as inference-time candidate selection does.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import torch

from pharmapick.perception.config import DetectorConfig, PerceptionConfig
from pharmapick.perception.detectors import Frame
from pharmapick.perception.regions import extract_candidates
from pharmapick.sim.scenes import SCENES, SceneConfig
from pharmapick.training.config import EnvConfig, TrainConfig
from pharmapick.validation import Allowed, checked, first_violation, option, show

__all__ = ["add_arguments", "check", "run"]

_OPTIONS = {"perception.crop_size": "--crop-size", "perception.detector.name": "--detector"}
"""The config key each cross-checked option sets."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the perception benchmark's options (defaults and ranges: the training config's fields)."""
    parser.add_argument("--images", type=checked(int, Allowed(ge=1)), default=300, help="timed images")
    parser.add_argument("--warmup", type=checked(int, Allowed(ge=0)), default=20, help="untimed images first")
    count = checked(int, Allowed(ge=1))
    parser.add_argument("--scenes", type=count, default=50, help="distinct sim scenes cycled through")
    parser.add_argument("--scene", **option(SceneConfig, "name", choices=tuple(SCENES)))
    parser.add_argument("--detector", **option(DetectorConfig, "name"))
    parser.add_argument("--crop-size", **option(PerceptionConfig, "crop_size"))
    parser.add_argument("--spacing-px", **option(PerceptionConfig, "spacing_px"))
    parser.add_argument("--max-candidates", **option(PerceptionConfig, "max_candidates"))
    parser.add_argument("--seed", **option(TrainConfig, "seed"))


def _config(args: argparse.Namespace) -> TrainConfig:
    """What the benchmark measures as a training config: uncut crops (no crop pool), the default self_ddpg nets."""
    from pharmapick.agents import algo_config

    perception = PerceptionConfig(
        detector=DetectorConfig(name=args.detector),
        crop_size=args.crop_size,
        crop_pool=1,
        spacing_px=args.spacing_px,
        max_candidates=args.max_candidates,
    )
    return TrainConfig(algo=algo_config("self_ddpg"), env=EnvConfig(scene=SCENES[args.scene]), perception=perception)


def check(args: argparse.Namespace) -> str | None:
    """The crop fits the camera and the networks, the detector its input: train.py's rules, in option names."""
    problem = first_violation(_config(args))
    if problem is None:
        return None
    return f"{_OPTIONS.get(problem.key, problem.key)} {show(problem.value)}: {problem.allowed}"


def _sim_frames(args) -> tuple[list[Frame], list[np.ndarray], list[int], object]:
    from pharmapick.envs import make_env

    env = make_env(args.scene, "gantry", seed=args.seed)
    frames, tables, targets = [], [], []
    try:
        for _ in range(args.scenes):
            td = env.reset()
            obs = {k: v.numpy() for k, v in td.items() if k != "outcome"}
            frame = Frame.from_mapping(obs)
            frames.append(frame)
            targets.append(int(td["target_drug"]))
            tables.append(frame.table_depth())  # fixed camera geometry: the transform caches this too
        return frames, tables, targets, env.catalogue
    finally:
        env.close()


def _default_scorer(crop_size: int):
    from torchrl.data import Bounded, Composite, Unbounded

    from pharmapick.agents import make_agent
    from pharmapick.agents.candidate_choice import make_candidate_selector

    obs_spec = Composite(observation=Unbounded((4, crop_size, crop_size)))
    act_spec = Bounded(-1.0, 1.0, (6,))
    agent = make_agent("self_ddpg", obs_spec, act_spec)
    return make_candidate_selector(agent).score


def run(args: argparse.Namespace) -> dict:
    """Time detect + candidates + batched scoring per image; returns the figures as a dict."""
    from pharmapick.perception.config import make_detector

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    frames, tables, targets, catalogue = _sim_frames(args)
    detector = make_detector(DetectorConfig(name=args.detector), catalogue, seed=args.seed)
    score = _default_scorer(args.crop_size)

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
            pool=1,  # uncut 4-channel RGB-D crops, what _default_scorer reads
            box_channels=False,
            table_depth=tables[j],
            max_candidates=args.max_candidates,
        )
        if len(c):
            with torch.no_grad():
                q = score(torch.from_numpy(c.crops))  # [K]: Q(c_k, mu(c_k)), one batched pass
            int(q.argmax())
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
