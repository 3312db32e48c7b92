"""Calibrate a cell's camera: ``python -m pharmapick.calibrate out=PATH.json [seed=N] [train.py overrides ...]``.

Builds the cell train.py would build for run seed ``seed`` (its first collection worker's env seed: the same camera
mounting, field of view and lights; ``randomization=...`` and the other overrides as for train.py), renders a
ChArUco board in it from several poses and estimates the camera (:mod:`pharmapick.sim.calibration`). Writes the
calibration JSON (K at the calibration's resolution, T_world_cam, the reprojection error and the error against the
simulator's truth in mm, degrees and focal %) whole to ``out`` and prints it as one JSON line. Training and
evaluation use such a file with ``env.randomization.calibration=PATH.json``. A bad argument is one line and exit 2.
The error over many cells (the evaluation's): ``python -m pharmapick.bench calibration --scene tote --cells 50``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

from pharmapick.validation import ConfigError, require_valid


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-h", "--help") for a in args):
        print(__doc__)
        return 0
    own = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in args if a.split("=", 1)[0] == "out" and "=" in a}
    rest = [a for a in args if a.split("=", 1)[0] != "out"]
    out = own.get("out")
    if not out or not out.endswith(".json"):
        print("error: out=PATH.json is required (where the calibration is written)", file=sys.stderr)
        return 2
    try:
        from pharmapick.training.config import compose_config

        cfg = compose_config(rest)
        require_valid(cfg)
    except (ConfigError, ValueError) as err:
        print(f"error: {(str(err).splitlines() or [type(err).__name__])[0]}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 (Hydra's override and composition errors: one line)
        print(f"error: {type(err).__name__}: {(str(err).splitlines() or [''])[0]}", file=sys.stderr)
        return 2
    from pharmapick.seeding import run_streams
    from pharmapick.training.factories import make_base_env

    cfg.env.randomization = replace(cfg.env.randomization, calibration="estimate")
    env = make_base_env(cfg, run_streams(cfg.seed).env(0))
    try:
        env.reset()
        calib = env.task.sensing.calibration
        path = calib.save(out)
    finally:
        env.close()
    print(json.dumps({"out": str(path), **calib.to_json()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
