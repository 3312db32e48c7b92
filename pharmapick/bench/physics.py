"""Physics steps per attempt, and whether fewer of them change what happens: today's settings against the reference.

``python -m pharmapick.bench physics --scene clutter --scenes 1000 --json`` runs the scripted grasp on the same
fixed scenes twice in one process: once with the reference physics schedule (the whole settle after placing the boxes,
always, every pack in the physics) and once with today's (the settle stops when the boxes are at rest,
:attr:`~pharmapick.sim.scenes.SceneConfig.rest_speed`; ``--contact-radius R``: only the packs near the grasp take part,
:attr:`~pharmapick.sim.scenes.SceneConfig.contact_radius`). Scene ``i`` is episode ``i`` of the seed. Even scenes are
grasped at the centre of the requested pack's top face; odd ones off it (x, y ~ N(0, 12 mm), z +-4 mm, yaw
+-0.5 rad, from the scene's own stream), so that failures (tilts, lost seals, interlock verdicts) are exercised too.
It reports the outcome agreement, every disagreement (scene, reason before, reason now), physics steps (``mj_step``
counts, the settle included) and ms per attempt of each schedule. ``--bellows-deg 25`` gives both the tote picker's
bellows cup (``env=tote``'s ``env.criteria.bellows_deg``); each archetype's centre grasps then say what it lifts.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections import Counter
from dataclasses import replace

import mujoco
import numpy as np

from pharmapick.bench.parts import Timed
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.scenes import SCENES, SceneConfig
from pharmapick.training.config import RANDOMIZATION_PRESETS, RobotConfig, TrainConfig, randomization_preset
from pharmapick.validation import Allowed, checked, option

__all__ = ["REFERENCE_REST_SPEED", "add_arguments", "check", "run"]

REFERENCE_REST_SPEED = 0.0
"""The reference physics schedule as a setting of today's code: the whole settle, always (no rest check)."""

_OFFSET_SEED = 0x0FF5E7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the physics benchmark's options."""
    parser.add_argument("--robot", **option(RobotConfig, "name"))
    parser.add_argument("--scene", **option(SceneConfig, "name", choices=tuple(SCENES)))
    parser.add_argument("--scenes", type=checked(int, Allowed(ge=1)), default=1000, help="fixed scenes (%(default)s)")
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument(
        "--randomization", choices=RANDOMIZATION_PRESETS, default="standard", help="domain randomization (%(default)s)"
    )
    parser.add_argument(
        "--rest-speed", **option(SceneConfig, "rest_speed", help="today's schedule with this rest speed (m/s)")
    )
    parser.add_argument(
        "--contact-radius",
        **option(SceneConfig, "contact_radius", help="today's schedule with this contact radius (m; 0: every pack)"),
    )
    parser.add_argument(
        "--catalogue",
        choices=("paper", "generated", "heldout"),
        default="paper",
        help="the drugs: the paper's, the generated catalogue's training SKUs or its held-out ones (%(default)s); "
        "the report gives each pack archetype's outcomes (the name's prefix)",
    )
    parser.add_argument(
        "--bellows-deg",
        **option(GraspCriteria, "bellows_deg", help="the cup head's tilt to meet a leaning face (degrees; 0: rigid)"),
    )
    parser.add_argument("--show", type=checked(int, Allowed(ge=0)), default=20, help="disagreements listed")


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none: each option's own range is checked as it is parsed)."""
    return None


def grasp_pose(env, scene: int) -> np.ndarray:
    """The scripted grasp of scene ``scene``: the top face's centre (even scenes) or a seeded offset from it (odd)."""
    from pharmapick.sim.oracle import top_face_grasp

    pose = top_face_grasp(env)[0]
    if scene % 2:
        rng = np.random.default_rng([_OFFSET_SEED, scene])
        pose = pose + np.array([*rng.normal(0.0, 0.012, 2), rng.uniform(-0.004, 0.004), rng.uniform(-0.5, 0.5)])
    return pose


def _schedule(args: argparse.Namespace, rest_speed: float, contact_radius: float = 0.0) -> dict:
    import robosuite

    import pharmapick.sim.task  # noqa: F401
    from pharmapick.sim.robots import ROBOTS

    env = robosuite.make(
        "PharmacyPick",
        robots=ROBOTS[args.robot],
        catalogue=_catalogue(args.catalogue),
        scene=replace(SCENES[args.scene], rest_speed=rest_speed, contact_radius=contact_radius),
        seed=args.seed,
        criteria=GraspCriteria(bellows_deg=args.bellows_deg),
        cell=CellConfig(randomization=randomization_preset(args.randomization)),
    )
    raw = mujoco.mj_step
    steps = Timed(raw, count=lambda m, d, nstep=1: nstep)
    reasons: list[str] = []
    archetypes: list[str] = []
    try:
        mujoco.mj_step = steps
        t0 = time.perf_counter()
        for i in range(args.scenes):
            env.seeds.episode_index = i
            env.fast_reset()
            reasons.append(env.execute_grasp(grasp_pose(env, i))["reason"])
            archetypes.append(env.catalogue[env.target_drug].name.split("_")[0])
        seconds = time.perf_counter() - t0
    finally:
        mujoco.mj_step = raw
        env.close()
    return {
        "reasons": reasons,
        "archetypes": archetypes,
        "steps_per_attempt": round(steps.count / args.scenes, 1),
        "ms_per_attempt": round(1000 * seconds / args.scenes, 2),
    }


def _catalogue(name: str):
    """The bench's catalogue: the paper's, or the generated catalogue's ``train`` or ``heldout`` split."""
    if name == "paper":
        return None
    from pharmapick.training.config import compose_config, run_catalogue

    split = "heldout" if name == "heldout" else "train"
    return run_catalogue(compose_config(["catalogue=generated", f"catalogue.split={split}"]))


def _summary(schedule: dict) -> dict:
    """A schedule's costs, its outcomes, and each archetype's (the requested drug name's prefix) outcomes of the
    grasps at the top face's centre (the even scenes: what the physics allows a well-placed cup)."""
    out = {k: v for k, v in schedule.items() if k not in ("reasons", "archetypes")}
    out["reasons"] = dict(Counter(schedule["reasons"]))
    per: dict[str, Counter] = {}
    for kind, reason in list(zip(schedule["archetypes"], schedule["reasons"], strict=True))[::2]:
        per.setdefault(kind, Counter())[reason] += 1
    out["centre_grasps"] = {
        kind: {"attempts": (n := sum(c.values())), "success_rate": round(c["success"] / n, 3), "reasons": dict(c)}
        for kind, c in sorted(per.items())
    }
    return out


def run(args: argparse.Namespace) -> dict:
    """Run both schedules and return the agreement and their costs."""
    before = _schedule(args, REFERENCE_REST_SPEED)
    now = _schedule(args, args.rest_speed, args.contact_radius)
    differ = [(i, a, b) for i, (a, b) in enumerate(zip(before["reasons"], now["reasons"], strict=True)) if a != b]
    return {
        "scene": args.scene,
        "robot": args.robot,
        "randomization": args.randomization,
        "scenes": args.scenes,
        "contact_radius": args.contact_radius,
        "bellows_deg": args.bellows_deg,
        "agreement": round(1 - len(differ) / args.scenes, 4),
        "disagreements": len(differ),
        "listed": [{"scene": i, "reference": a, "now": b} for i, a, b in differ[: args.show]],
        "reference": _summary(before),
        "now": _summary(now),
        "catalogue": args.catalogue,
        "steps_ratio": round(now["steps_per_attempt"] / before["steps_per_attempt"], 3),
        "machine": f"{platform.machine()} {os.cpu_count()} cores",
    }
