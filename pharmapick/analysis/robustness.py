"""The robustness table: ``python -m pharmapick.analysis.robustness --run NAME=CHECKPOINT ... [--episodes N]``.

Every checkpoint is evaluated (:mod:`pharmapick.analysis.evaluate`, on the same fresh evaluation scenes: seeds from
``--seed``) once per row of :data:`ROWS`: the clean cell (``randomization=none``), then each factor alone at its
``shifted`` extreme on top of it, then all of ``shifted`` at once. Writes ``OUT/<run>/<row>/result.json`` (the
evaluation report, its episodes in ``episodes.mcap`` unless ``--no-mcap``), ``OUT/robustness.json`` and
``OUT/robustness.md`` (success with its Wilson 95% interval, wrong packs lifted, correct packs the interlock refused,
per row and run). A row with its result.json in OUT is read, not run again (``--force`` reruns it); a row cut off
before it has one runs again from scratch, so an interrupted table resumes. The factors with a +- range
(``light_dir_rad``, ``camera_mount_*``) are drawn within it per cell, not set at its end.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pharmapick.validation import Allowed, OneLineParser, checked

ROWS: dict[str, tuple[str, list[str]]] = {
    "clean": ("the clean cell (randomization=none)", []),
    "darker": ("lights at 55%, ambient 60%", ["light_scale=[0.55,0.55]", "ambient_scale=[0.6,0.6]"]),
    "brighter": ("lights at 150%, ambient 140%", ["light_scale=[1.5,1.5]", "ambient_scale=[1.4,1.4]"]),
    "underexposed": ("image 30% darker (exposure 0.7)", ["exposure=[0.7,0.7]"]),
    "lights_moved": (
        "main light up to 0.5 rad off, 3 extra lamps, 3000 K",
        ["light_dir_rad=0.5", "extra_lights=[3,3]", "color_temp_k=[3000.0,3000.0]"],
    ),
    "unseen_label_art": ("label art variants 8-15 (never trained on)", ["label_variants=[8,15]"]),
    "bright_table": ("table 0.25 brighter (outside standard)", ["table_shade=[0.25,0.25]"]),
    "depth_noise": (
        "RGB-D noise of shifted (2 mm at 0.7 m, dropouts, holes)",
        [
            "rgb_noise=4.0",
            "depth_noise=0.004",
            "depth_correlated_m=0.001",
            "depth_scale_std=0.002",
            "depth_quantum_m=0.001",
            "depth_edge_dropout=0.6",
            "depth_dark_dropout=0.6",
            "depth_holes=[0,4]",
        ],
    ),
    "camera_mounted_off": (
        "camera mounted up to 15 mm / 3 deg off, calibrated (estimate)",
        ["camera_mount_mm=15.0", "camera_mount_deg=3.0", "camera_fovy_deg=3.0", "calibration=estimate"],
    ),
    "pose_1cm_wrong": ("camera pose known 1 cm wrong", ["calibration_error_mm=10.0"]),
    "pose_1deg_wrong": ("camera pose known 1 degree wrong", ["calibration_error_deg=1.0"]),
    "shifted": ("all of randomization=shifted", None),
}
"""Row name -> (what it is, its ``env.randomization`` overrides on top of ``randomization=none``; None: the
``shifted`` preset whole)."""


def row_overrides(row: str) -> list[str]:
    """The evaluate overrides of a row."""
    _, fields = ROWS[row]
    if fields is None:
        return ["randomization=shifted"]
    return ["randomization=none", *(f"env.randomization.{f}" for f in fields)]


def _table(results: dict, runs: list[str]) -> str:
    lines = [
        "| factor (alone, at its `shifted` extreme) | " + " | ".join(runs) + " |",
        "|---|" + "---|" * len(runs),
    ]
    for row, (what, _) in ROWS.items():
        cells = []
        for run in runs:
            r = results.get(run, {}).get(row)
            if r is None:
                cells.append("-")
                continue
            n = r["episodes"]
            lifted, refused = r["mispicks"], r["reasons"].get("interlock_rejected", 0)
            cells.append(
                f"{r['success_rate']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]; wrong {lifted}/{n}; "
                f"refused {refused}"
            )
        lines.append(f"| {row}: {what} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m pharmapick.analysis.robustness", description=__doc__)
    parser.add_argument("--run", action="append", required=True, metavar="NAME=CHECKPOINT", help="a column")
    parser.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="NAME:KEY=VALUE",
        help="an evaluate override for run NAME's every row (e.g. its detector weights)",
    )
    parser.add_argument("--episodes", type=checked(int, Allowed(ge=1)), default=200)
    parser.add_argument("--seed", type=checked(int, Allowed(ge=0)), default=5_000_000, help="first evaluation seed")
    parser.add_argument("--workers", type=checked(int, Allowed(ge=0)), default=0, help="evaluate's processes")
    parser.add_argument("--rows", nargs="+", choices=tuple(ROWS), default=list(ROWS))
    parser.add_argument("--out", default="outputs/robustness")
    parser.add_argument("--no-mcap", action="store_true", help="no episodes.mcap per row")
    parser.add_argument("--force", action="store_true", help="rerun rows already in OUT")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    runs = {}
    for spec in args.run:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            print(f"error: --run {spec!r}: expected NAME=CHECKPOINT", file=sys.stderr)
            return 2
        runs[name] = path
    extra_for: dict[str, list[str]] = {name: [] for name in runs}
    for spec in args.override:
        name, sep, override = spec.partition(":")
        if not sep or name not in runs or "=" not in override:
            print(
                f"error: --override {spec!r}: expected NAME:KEY=VALUE with NAME one of {', '.join(runs)}",
                file=sys.stderr,
            )
            return 2
        extra_for[name].append(override)
    from pharmapick.analysis.evaluate import main as evaluate

    out = Path(args.out)
    results: dict[str, dict] = {}
    for name, ckpt in runs.items():
        for row in args.rows:
            where = out / name / row
            done = where / "result.json"
            if args.force or not done.is_file():
                if where.exists():  # forced, or a row cut off before its result.json: its files go, it runs again
                    for f in where.iterdir():
                        f.unlink()
                extra = ["recording.mode=off"] if args.no_mcap else []
                own = [f"checkpoint={ckpt}", f"episodes={args.episodes}", f"seed={args.seed}", f"out={where}"]
                status = evaluate([*own, f"workers={args.workers}", *row_overrides(row), *extra_for[name], *extra])
                if status != 0:
                    return status
            results.setdefault(name, {})[row] = json.loads(done.read_text())
    table = _table(results, list(runs))
    tmp = out / "robustness.json.tmp"
    report = {"episodes": args.episodes, "seed": args.seed, "runs": runs, "overrides": extra_for, "results": results}
    tmp.write_text(json.dumps(report))
    tmp.replace(out / "robustness.json")
    tmp_md = out / "robustness.md.tmp"
    tmp_md.write_text(table)
    tmp_md.replace(out / "robustness.md")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
