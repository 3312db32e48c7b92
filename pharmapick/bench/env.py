"""Simulation benchmark: grasp attempts per second (reset + render + one full scripted attempt, one process).

The oracle attempts grasp the centre of the requested drug's top face, so the run also reports the oracle
success rate. ``render_fps`` and ``physics_steps_per_s`` are measured inside the same run on the same compiled
model: every ``mujoco.mj_step`` and every RGB-D render the loop performs is timed, which gives the time raw
physics and raw rendering alone would need (``limit_attempts_per_s``) and how close the whole attempt comes to
it (``ratio``); the rest is Python overhead (placement, segmentation, control loop, outcome checks).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco

from pharmapick.bench.parts import Timed
from pharmapick.sim.cell.config import SEGMENTATION_MODES, CellConfig
from pharmapick.sim.scenes import SCENES, SceneConfig
from pharmapick.training.config import RANDOMIZATION_PRESETS, EnvConfig, RobotConfig, TrainConfig, randomization_preset
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the env benchmark's options (defaults and ranges: the training config's fields)."""
    parser.add_argument("--robot", **option(RobotConfig, "name"))
    parser.add_argument("--scene", **option(SceneConfig, "name", choices=tuple(SCENES)))
    attempts = "timed attempts (panda: use ~30; default %(default)s)"
    parser.add_argument("--attempts", type=checked(int, Allowed(ge=1)), default=300, help=attempts)
    parser.add_argument("--warmup", type=checked(int, Allowed(ge=0)), default=10, help="untimed attempts first")
    parser.add_argument("--width", **option(EnvConfig, "camera_width"))
    parser.add_argument("--height", **option(EnvConfig, "camera_height"))
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument(
        "--segmentation",
        type=checked(str, Allowed(choices=SEGMENTATION_MODES)),
        default="geometric",
        metavar="{" + ",".join(SEGMENTATION_MODES) + "}",
        help="instance segmentation in every observation (default %(default)s)",
    )
    parser.add_argument(
        "--randomization",
        choices=RANDOMIZATION_PRESETS,
        default="none",
        help="domain randomization (conf/randomization/); other than none, the same run also times none and prints "
        "the ratio (default %(default)s)",
    )


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none: each option's own range is checked as it is parsed)."""
    return None


def run(args: argparse.Namespace) -> dict:
    """Run the benchmark and return its figures (with ``--randomization`` other than none: that run's, plus the
    clean cell's timed in the same process as ``none`` and ``randomization_cost_ratio``)."""
    if args.randomization == "none":
        return _run(args, "none")
    out = _run(args, args.randomization)
    clean = _run(args, "none")
    out["none"] = {k: clean[k] for k in ("attempts_per_s", "ms_per_attempt", "oracle_success_rate", "reasons")}
    out["randomization_cost_ratio"] = round(out["attempts_per_s"] / clean["attempts_per_s"], 3)
    return out


def _run(args: argparse.Namespace, randomization: str) -> dict:
    import robosuite

    import pharmapick.sim.task  # noqa: F401
    from pharmapick.sim.camera import OverheadCamera
    from pharmapick.sim.oracle import top_face_grasp
    from pharmapick.sim.robots import ROBOTS

    env = robosuite.make(
        "PharmacyPick",
        robots=ROBOTS[args.robot],
        scene=args.scene,
        seed=args.seed,
        cell=CellConfig(
            camera_width=args.width,
            camera_height=args.height,
            segmentation=args.segmentation,
            randomization=randomization_preset(randomization),
        ),
    )
    try:
        reset = env.fast_reset
        for _ in range(args.warmup):
            reset()
            env.sensing.capture()
            env.execute_grasp(top_face_grasp(env)[0])
        raw = (mujoco.mj_step, mujoco.mj_forward, mujoco.mj_step1, mujoco.mj_step2)
        step = Timed(raw[0], count=lambda m, d, nstep=1: nstep)
        forward = Timed(raw[1])  # forward dynamics is physics too (placement, teleports)
        step1 = Timed(raw[2], count=lambda *a: 0)  # robosuite's env.step (Panda) splits each step in two
        step2 = Timed(raw[3])
        render = Timed(OverheadCamera.render)
        mujoco.mj_step, mujoco.mj_forward, mujoco.mj_step1, mujoco.mj_step2 = step, forward, step1, step2
        OverheadCamera.render = lambda self, *a, **k: render(self, *a, **k)
        reasons: dict[str, int] = {}
        successes = 0
        t0 = time.perf_counter()
        try:
            for _ in range(args.attempts):
                reset()
                env.sensing.capture()
                out = env.execute_grasp(top_face_grasp(env)[0])
                successes += bool(out["success"])
                reasons[out["reason"]] = reasons.get(out["reason"], 0) + 1
        finally:
            mujoco.mj_step, mujoco.mj_forward, mujoco.mj_step1, mujoco.mj_step2 = raw
            OverheadCamera.render = render.fn
        wall = time.perf_counter() - t0
        n = args.attempts
        physics_s = step.seconds + forward.seconds + step1.seconds + step2.seconds
        per_attempt_physics = physics_s / n
        per_attempt_render = render.seconds / n
        limit = 1.0 / (per_attempt_physics + per_attempt_render)
        attempts_per_s = n / wall
        return {
            "robot": args.robot,
            "scene": args.scene,
            "image": [args.height, args.width],
            "segmentation": args.segmentation,
            "randomization": randomization,
            "attempts": n,
            "attempts_per_s": round(attempts_per_s, 2),
            "render_fps": round(render.count / render.seconds, 1),
            "physics_steps_per_s": round((step.count + step2.count) / (step.seconds + step1.seconds + step2.seconds)),
            "physics_steps_per_attempt": round((step.count + step2.count) / n, 1),
            "limit_attempts_per_s": round(limit, 2),
            "ratio": round(attempts_per_s / limit, 3),
            "ms_per_attempt": {
                "total": round(1000 * wall / n, 3),
                "physics": round(1000 * per_attempt_physics, 3),
                "render": round(1000 * per_attempt_render, 3),
                "overhead": round(1000 * (wall / n - per_attempt_physics - per_attempt_render), 3),
            },
            "oracle_success_rate": round(successes / n, 4),
            "reasons": reasons,
            "timestep": float(env.mj_model.opt.timestep),
            "threads": 1,
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cpus",
            "date": time.strftime("%Y-%m-%d"),
        }
    finally:
        env.close()
