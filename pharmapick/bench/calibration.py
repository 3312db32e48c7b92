"""Calibration benchmark: how far the camera a cell's ChArUco calibration estimates lies from the true one, over
many cells, and what a calibration costs.

``run(args)`` builds train.py's cell for ``env=SCENE`` (``catalogue=generated`` for the tote) and
``randomization=PRESET`` and calibrates ``--cells`` cells of seeds ``--seed``, ``--seed`` + 1, ... (the default
``--seed`` is the evaluation's first, ``trainer.eval_seed``: these are the cells an evaluation calibrates), as
``calibration: estimate`` does at each cell's first picture, without settling a scene. ``--views``, ``--subpix``,
``--fit`` and ``--render-scale`` change the levers (:class:`~pharmapick.sim.calibration.Method`; the defaults are
the shipped calibration, ``--views legacy --subpix 0 --fit per_view`` the one before issue 35). Figures: the
position error (mm), rotation error (degrees) and focal-length error (%) against the simulator's truth, mean and
max over the cells; the board fixture's own offset (the position floor); views found; seconds per calibration
(``--against-legacy``: the calibration before issue 35 on the same cells in the same run, and the time ratio;
``--pictures``: the told camera's error at each cell's first picture, the pick's camera vibration included).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pharmapick.sim.calibration import SCALE, Method
from pharmapick.training.config import TrainerConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "check", "run"]

_PRESETS = ("standard", "shifted")  # the presets that calibrate (none tells perception the true camera)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the calibration benchmark's options."""
    default = Method()
    parser.add_argument("--scene", choices=("multi_drug", "clutter", "tote"), default="tote", help="env group option")
    parser.add_argument("--randomization", choices=_PRESETS, default="standard", help="the cells' mounting draws")
    parser.add_argument("--cells", type=checked(int, Allowed(ge=1)), default=50, help="cells calibrated")
    first = "the first cell's seed (trainer.eval_seed)"
    parser.add_argument("--seed", **option(TrainerConfig, "eval_seed", help=first))
    parser.add_argument("--views", choices=("raised", "legacy"), default=default.views, help="board poses")
    subpix = "cornerSubPix half-window (px) on the detected corners, 0: none (default %(default)s)"
    parser.add_argument("--subpix", type=checked(int, Allowed(ge=0, le=10)), default=default.subpix, help=subpix)
    parser.add_argument("--fit", choices=("joint", "per_view"), default=default.fit, help="how K and T are fitted")
    scale = "render at this multiple of the working resolution (default %(default)s)"
    parser.add_argument("--render-scale", type=checked(int, Allowed(ge=1, le=4)), default=SCALE, help=scale)
    pictures = "also take each cell's first picture as an evaluation does (its scene settled) and report how far the "
    pictures += "camera perception is told then lies from the true one (the calibration and that pick's vibration)"
    parser.add_argument("--pictures", action="store_true", help=pictures)
    legacy = "also calibrate each cell as before issue 35 (in the same run: the time ratio)"
    parser.add_argument("--against-legacy", action="store_true", help=legacy)


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none)."""
    return None


LEGACY = Method(views="legacy", subpix=0, fit="per_view")
"""The calibration before issue 35: six views at most 0.10 m above the table, the detector's corners, the focal
length from the views' board frames."""


def run(args: argparse.Namespace) -> dict:
    """Calibrate the cells (with ``--against-legacy`` also by :data:`LEGACY`, cell by cell in the same run); the
    figures as a dict."""
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    method = Method(views=args.views, subpix=args.subpix, fit=args.fit, scale=args.render_scale)
    methods = [method] + ([LEGACY] if args.against_legacy else [])
    overrides = [f"env={args.scene}", f"randomization={args.randomization}"]
    overrides += ["catalogue=generated"] if args.scene == "tote" else []
    cfg = compose_config(overrides)
    env = make_base_env(cfg, args.seed)
    task = env.task
    rows = {m: [] for m in methods}
    seconds = {m: [] for m in methods}
    failed = dict.fromkeys(methods, 0)
    told = []
    task.sensing.calibration_method = method
    try:
        for seed in range(args.seed, args.seed + args.cells):
            task.reseed(seed)
            if args.pictures:  # the evaluation's path: the scene placed, the cell calibrated at its first picture
                task.fast_reset()
                try:
                    task.sensing.capture()
                    told.append(task.sensing.told_error)
                except RuntimeError:  # its calibration failed (counted below)
                    pass
            else:
                task.placement.draw_cell()
            fixture_mm = float(np.linalg.norm(task.placement.cell.fixture) * 1000)
            for m in methods:
                t0 = time.perf_counter()
                try:
                    calib = task.sensing.estimate_calibration(m)
                except RuntimeError:  # the board found in fewer than 3 views
                    failed[m] += 1
                    continue
                seconds[m].append(time.perf_counter() - t0)
                e = calib.error
                rows[m].append((e["position_mm"], e["rotation_deg"], e["focal_pct"], fixture_mm, calib.views))
    finally:
        env.close()
    out = {
        "scene": args.scene,
        "randomization": args.randomization,
        "camera_above_table_m": float(cfg.env.camera_above_table),
        "cells": args.cells,
        "first_seed": args.seed,
        **_figures(method, rows[method], seconds[method], failed[method]),
    }
    if args.pictures:
        t = np.array(told, dtype=float).reshape(-1, 2)
        out["told_mm_mean_max"] = [round(float(t[:, 0].mean()), 4), round(float(t[:, 0].max()), 4)]
        out["told_deg_mean_max"] = [round(float(t[:, 1].mean()), 4), round(float(t[:, 1].max()), 4)]
    if args.against_legacy:
        out["legacy"] = _figures(LEGACY, rows[LEGACY], seconds[LEGACY], failed[LEGACY])
        out["s_ratio_to_legacy"] = round(out["s_per_cell"] / max(out["legacy"]["s_per_cell"], 1e-9), 3)
    return out


def _figures(method: Method, rows: list, seconds: list, failed: int) -> dict:
    a = np.array(rows, dtype=float).reshape(-1, 5)

    def stat(col: int) -> list[float]:
        return [round(float(a[:, col].mean()), 4), round(float(a[:, col].max()), 4)] if len(a) else [0.0, 0.0]

    return {
        "method": vars(method),
        "failed": failed,
        "position_mm_mean_max": stat(0),
        "rotation_deg_mean_max": stat(1),
        "focal_pct_mean_max": stat(2),
        "fixture_mm_mean_max": stat(3),
        "views_min": int(a[:, 4].min()) if len(a) else 0,
        "s_per_cell": round(float(np.mean(seconds[1:] or seconds)), 4) if seconds else 0.0,
        "s_first_cell": round(seconds[0], 4) if seconds else 0.0,  # with the rig's model and renderer built
    }
