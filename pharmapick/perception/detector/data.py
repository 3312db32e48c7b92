"""Labelled renders for the learned detector: ``python -m pharmapick.perception.detector.data OUT [...]``.

Frames come from the project's own environment (:func:`pharmapick.envs.make_env`, the ``--scenes`` presets,
episodes of one seed per scene, the same scenes train.py sees for that seed). Labels are exact, from the
simulator: each pack's whole top face projected into the image (:func:`true_boxes`, the ``Detection`` box
convention) and its visible part (the instance segmentation restricted to that projection: side faces and
covered parts are excluded, :func:`visible_top_faces`).

Each scene is written to ``OUT/<scene>.npz``: ``x`` uint8 [N, 4, 128, 128] (the network input, see
:func:`pharmapick.perception.detector.model.net_input`), ``cells`` uint8 [N, 64, 64] (slot + 1 of the visible top face
covering each stride-4 cell's centre pixel, 0 none), ``boxes`` float32 [N, M, 5], ``drugs`` int16 [N, M]
(-1: no pack), ``visible_px`` int32 [N, M] (visible top-face pixels at camera resolution) and ``target`` int16 [N]
(the requested slot), plus ``meta.json`` with the command line, scenes, seeds and counts.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pharmapick.perception.camera import world_to_pixel
from pharmapick.perception.detector.metrics import MIN_VISIBLE_PX
from pharmapick.perception.detector.model import STRIDE, net_input
from pharmapick.perception.detectors import Frame, canonical_box
from pharmapick.sim.randomization import PRESETS
from pharmapick.validation import Allowed, OneLineParser, checked

__all__ = ["DATA_SCENES", "LabelledFrame", "labelled_frames", "true_boxes", "visible_top_faces", "main"]

DATA_SCENES = ("clutter", "multi_drug", "identical_pair", "tote")
CATALOGUES = ("paper", "generated", "heldout")
"""The catalogues data and benchmarks draw from: the paper's, the generated one's train split or its held-out SKUs."""
MAX_PACKS = 9  # the most packs the paper catalogue's scenes hold (a tote's files hold its own count)


def _rotations(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices [N, 3, 3] of quaternions (w, x, y, z) [N, 4]."""
    w, x, y, z = np.moveaxis(np.asarray(quat, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def top_face_corners(box_pose: np.ndarray, box_size: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Image corners [N, 4, 2] (u, v) of each box's upward face (the face whose normal is closest to world +z)."""
    pose = np.asarray(box_pose, np.float64).reshape(-1, 7)
    half = np.asarray(box_size, np.float64).reshape(-1, 3) / 2
    R = _rotations(pose[:, 3:7])
    out = np.zeros((len(pose), 4, 2))
    for i in range(len(pose)):
        k = int(np.argmax(np.abs(R[i, 2])))
        a, b = [j for j in range(3) if j != k]
        centre = pose[i, :3] + np.sign(R[i, 2, k]) * R[i, :, k] * half[i, k]
        ea, eb = R[i, :, a] * half[i, a], R[i, :, b] * half[i, b]
        corners = np.stack([centre + ea + eb, centre - ea + eb, centre - ea - eb, centre + ea - eb])
        out[i] = world_to_pixel(corners, K, T)[0]
    return out


def true_boxes(corners: np.ndarray) -> np.ndarray:
    """Canonical rotated boxes [N, 5] (cx, cy, w, h, theta) of top-face corners [N, 4, 2]."""
    boxes = np.zeros((len(corners), 5), np.float32)
    for i, c in enumerate(corners):
        (cx, cy), (w, h), ang = cv2.minAreaRect(c.astype(np.float32))
        boxes[i] = canonical_box(cx, cy, w, h, np.deg2rad(ang))
    return boxes


def visible_top_faces(segmentation: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Slot + 1 where a pack's top face is seen (segmentation inside its projected top face), 0 elsewhere."""
    seg = np.asarray(segmentation).reshape(np.shape(segmentation)[:2])
    out = np.zeros(seg.shape, np.uint8)
    for i, c in enumerate(corners):
        face = np.zeros(seg.shape, np.uint8)
        cv2.fillPoly(face, [np.rint(c * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        out[(seg == i + 1) & face.astype(bool)] = i + 1
    return out


@dataclass
class LabelledFrame:
    """One render with its exact labels (camera resolution)."""

    frame: Frame
    boxes: np.ndarray  # float32 [N, 5], whole top faces
    drugs: np.ndarray  # int [N]
    visible: np.ndarray  # uint8 [H, W], slot + 1 of the visible top face
    visible_px: np.ndarray  # int [N]
    target: int


def _scene_env(scene: str, seed: int, randomization: str, catalogue: str):
    """The env train.py builds for ``env=scene catalogue=catalogue`` (its camera too: the tote's is higher), with
    the segmentation the labels need and perception told the true camera; ``heldout``: the generated catalogue's
    held-out SKUs."""
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    split = ["catalogue.split=heldout"] if catalogue == "heldout" else []  # heldout: the generated held-out SKUs
    group = "generated" if catalogue == "heldout" else catalogue
    overrides = [f"env={scene}", f"catalogue={group}", *split, f"randomization={randomization}", "detector=oracle"]
    return make_base_env(compose_config([*overrides, "env.randomization.calibration=truth"]), seed)


def labelled_frames(
    scene: str, seed: int, count: int, randomization: str = "none", cell_every: int = 0, catalogue: str = "paper"
) -> Iterator[LabelledFrame]:
    """``count`` episodes of ``scene`` under ``seed`` (train.py's scenes for that seed), each with its labels.

    ``randomization``: a ``conf/randomization`` preset; the labels always project through the true camera (the data
    set is told the truth, so its labels are exact). ``cell_every`` > 0: a new cell (camera mounting, lights, table)
    every this many images, cell c seeded ``named_seed(seed, "randomization", c)``; 0: one cell, episodes of ``seed``.
    """
    from dataclasses import replace

    from pharmapick.envs import make_env
    from pharmapick.seeding import named_seed
    from pharmapick.training.config import randomization_preset

    if catalogue == "paper" and scene != "tote":  # as the shipped weights' data were rendered
        rand = replace(randomization_preset(randomization), calibration="truth")
        env = make_env(scene, "gantry", seed=seed, randomization=rand)
    else:
        env = _scene_env(scene, seed, randomization, catalogue)
    try:
        for i in range(count):
            if cell_every and i % cell_every == 0:
                env.set_seed(named_seed(seed, "randomization", i // cell_every))
            td = env.reset()
            obs = {k: v.numpy() for k, v in td.items() if k != "outcome"}
            frame = Frame.from_mapping(obs)
            corners = top_face_corners(obs["box_pose"], obs["box_size"], frame.K, frame.T_world_cam)
            visible = visible_top_faces(frame.segmentation, corners)
            n = len(corners)
            yield LabelledFrame(
                frame=frame,
                boxes=true_boxes(corners),
                drugs=np.asarray(obs["box_drug"], np.int64),
                visible=visible,
                visible_px=np.bincount(visible.ravel(), minlength=n + 1)[1 : n + 1],
                target=int(np.ravel(obs["target_slot"])[0]),
            )
    finally:
        env.close()


def render_scene(
    scene: str,
    seed: int,
    count: int,
    progress: bool = True,
    randomization: str = "none",
    cell_every: int = 0,
    catalogue: str = "paper",
) -> dict[str, np.ndarray]:
    """The arrays of ``OUT/<scene>.npz`` (module doc) for ``count`` episodes (see :func:`labelled_frames`)."""
    from tqdm import tqdm

    x = np.zeros((count, 4, 128, 128), np.uint8)
    cells = np.zeros((count, 64, 64), np.uint8)
    packs = 40 if scene == "tote" else MAX_PACKS
    boxes = np.zeros((count, packs, 5), np.float32)
    drugs = np.full((count, packs), -1, np.int16)
    vis = np.zeros((count, packs), np.int32)
    target = np.zeros(count, np.int16)
    it = labelled_frames(scene, seed, count, randomization, cell_every, catalogue)
    for i, lf in enumerate(tqdm(it, total=count, desc=f"{scene} seed {seed}", disable=not progress)):
        f = lf.frame
        x[i] = net_input(f.rgb, f.depth, f.table_depth())
        half = STRIDE // 2
        cells[i] = lf.visible[half::STRIDE, half::STRIDE]
        n = len(lf.boxes)
        boxes[i, :n], drugs[i, :n], vis[i, :n], target[i] = lf.boxes, lf.drugs, lf.visible_px, lf.target
    return {"x": x, "cells": cells, "boxes": boxes, "drugs": drugs, "visible_px": vis, "target": target}


def main(argv: list[str] | None = None) -> int:
    """Render the data set; one line and exit status 2 on a bad argument."""
    parser = OneLineParser(prog="python -m pharmapick.perception.detector.data", description=__doc__)
    parser.add_argument("out", help="output folder (keep it under outputs/: data sets are not committed)")
    parser.add_argument(
        "--scenes",
        type=checked(str, Allowed(choices=DATA_SCENES)),
        nargs="+",
        default=list(DATA_SCENES),
        help="scene presets to render",
    )
    parser.add_argument(
        "--images",
        type=checked(int, Allowed(ge=1)),
        nargs="+",
        default=[3000],
        help="images per scene (one or one each)",
    )
    parser.add_argument(
        "--seed",
        type=checked(int, Allowed(ge=0)),
        default=1000,
        help="scene k is rendered with seed + k (default 1000)",
    )
    parser.add_argument(
        "--randomization",
        choices=PRESETS,
        default="none",
        help="domain randomization of the renders (conf/randomization/; default %(default)s)",
    )
    parser.add_argument(
        "--cell-every",
        type=checked(int, Allowed(ge=0)),
        default=0,
        help="a new cell (camera mounting, lights, table) every this many images (0: one cell; default %(default)s)",
    )
    parser.add_argument(
        "--catalogue",
        choices=CATALOGUES,
        default="paper",
        help="the catalogue the scenes draw from (generated: its train split; heldout: its held-out SKUs; default "
        "%(default)s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if len(args.images) not in (1, len(args.scenes)):
        print(f"error: --images: give one count or one per scene ({len(args.scenes)})", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    counts = args.images * len(args.scenes) if len(args.images) == 1 else args.images
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    words = sys.argv[1:] if argv is None else argv
    meta = {"command": " ".join(["python -m pharmapick.perception.detector.data", *words]), "scenes": {}}
    for k, (scene, count) in enumerate(zip(args.scenes, counts, strict=True)):
        seed = args.seed + k
        t0 = time.perf_counter()
        arrays = render_scene(scene, seed, count, not args.quiet, args.randomization, args.cell_every, args.catalogue)
        np.savez_compressed(out / f"{scene}.npz", **arrays)
        visible = int((arrays["visible_px"] >= MIN_VISIBLE_PX).sum())
        meta["scenes"][scene] = {
            "seed": seed,
            "randomization": args.randomization,
            "cell_every": args.cell_every,
            "catalogue": args.catalogue,
            "images": count,
            "visible_packs": visible,
            "seconds": round(time.perf_counter() - t0, 1),
        }
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
