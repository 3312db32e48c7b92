"""Labelled renders for the learned detector: ``python -m pharmapick.detector_data OUT [...]``.

Frames come from the project's own environment (:func:`pharmapick.envs.make_env`, the ``--scenes`` presets,
episodes of one seed per scene, the same scenes train.py sees for that seed); their labels, exact from the
simulator, and the files' format are :mod:`pharmapick.perception.detector.data`'s. Each scene is written to
``OUT/<scene>.npz``, plus ``meta.json`` with the command line, scenes, seeds and counts.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pharmapick.perception.detector.data import LabelledFrame, scene_arrays
from pharmapick.perception.detector.metrics import MIN_VISIBLE_PX
from pharmapick.sim.randomization import PRESETS
from pharmapick.validation import Allowed, OneLineParser, checked

__all__ = ["CATALOGUES", "DATA_SCENES", "labelled_frames", "main", "render_scene"]

DATA_SCENES = ("clutter", "multi_drug", "identical_pair", "tote")
CATALOGUES = ("paper", "generated", "heldout")
"""The catalogues data and benchmarks draw from: the paper's, the generated one's train split or its held-out SKUs."""
MAX_PACKS = 9  # the most packs the paper catalogue's scenes hold (a tote's files hold its own count)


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
            yield LabelledFrame.from_observation({k: v.numpy() for k, v in td.items() if k != "outcome"})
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
    input_downsample: int = 2,
) -> dict[str, np.ndarray]:
    """The arrays of ``OUT/<scene>.npz`` (:mod:`pharmapick.perception.detector.data`) for ``count`` episodes (see
    :func:`labelled_frames`), the network input at 1/``input_downsample`` of the camera's resolution."""
    from tqdm import tqdm

    it = labelled_frames(scene, seed, count, randomization, cell_every, catalogue)
    frames = tqdm(it, total=count, desc=f"{scene} seed {seed}", disable=not progress)
    return scene_arrays(frames, count, 40 if scene == "tote" else MAX_PACKS, input_downsample)


def main(argv: list[str] | None = None) -> int:
    """Render the data set; one line and exit status 2 on a bad argument."""
    parser = OneLineParser(prog="python -m pharmapick.detector_data", description=__doc__)
    parser.add_argument("out", help="output folder (keep it under outputs/: data sets are not committed)")
    nonnegative, positive = checked(int, Allowed(ge=0)), checked(int, Allowed(ge=1))
    add = parser.add_argument
    scenes = checked(str, Allowed(choices=DATA_SCENES))
    add("--scenes", type=scenes, nargs="+", default=list(DATA_SCENES), help="scene presets to render")
    add("--images", type=positive, nargs="+", default=[3000], help="images per scene (one or one each)")
    add("--seed", type=nonnegative, default=1000, help="scene k is rendered with seed + k (default 1000)")
    add("--randomization", choices=PRESETS, default="none", help="conf/randomization/ (default %(default)s)")
    every = "a new cell (camera, lights, table) every this many images (0: one cell; default %(default)s)"
    add("--cell-every", type=nonnegative, default=0, help=every)
    catalogues = "the scenes' catalogue (generated: its train split; heldout: its held-out SKUs; default %(default)s)"
    add("--catalogue", choices=CATALOGUES, default="paper", help=catalogues)
    resolution = "camera pixels per network input pixel: 2 (128 x 128, the default) or 1 (the full 256 x 256 picture)"
    add("--input-downsample", type=int, choices=(1, 2), default=2, help=resolution)
    parser.add_progress_option()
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
    meta = {"command": " ".join(["python -m pharmapick.detector_data", *words]), "scenes": {}}
    for k, (scene, count) in enumerate(zip(args.scenes, counts, strict=True)):
        seed = args.seed + k
        t0 = time.perf_counter()
        arrays = render_scene(
            scene,
            seed,
            count,
            not args.quiet,
            args.randomization,
            args.cell_every,
            args.catalogue,
            args.input_downsample,
        )
        np.savez_compressed(out / f"{scene}.npz", **arrays)
        visible = int((arrays["visible_px"] >= MIN_VISIBLE_PX).sum())
        meta["scenes"][scene] = {
            "seed": seed,
            "randomization": args.randomization,
            "cell_every": args.cell_every,
            "catalogue": args.catalogue,
            "input_downsample": args.input_downsample,
            "images": count,
            "visible_packs": visible,
            "seconds": round(time.perf_counter() - t0, 1),
        }
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
