"""Compare algorithms across a sweep: ``python -m pharmapick.compare MULTIRUN_DIR [--out DIR]``.

Reads every run directory under MULTIRUN_DIR (its ``config.yaml`` and ``logs/**/scalars/eval/*.csv``) and writes
``report.md`` with: success rate vs grasp attempts per algorithm (mean over seeds, 95% bootstrap interval; the
paper's Fig. 14/15), a final table per algorithm and scene (mean, IQM and 95% bootstrap interval of the final
evaluation success; detection accuracy: Cornell rectangle metric and suction-point accuracy; mis-picks), and the
attempts each run needed to reach 95% evaluation success (first evaluation whose Wilson lower bound is >= 0.95).
Where a run directory also holds ``eval_fresh/result.json`` (``python -m pharmapick.evaluate checkpoint=RUN
out=RUN/eval_fresh seed=...``: the final checkpoint on scenes never used in training), the report adds a table of
those fresh evaluations (mean, IQM and bootstrap interval over seeds, pooled Wilson interval, mis-picks, failure
reasons) and a per-drug table. Statistics: ``scipy.stats.bootstrap`` (percentile, 2000 resamples, seeded) for the
intervals over seeds, ``scipy.stats.binomtest`` (Wilson) for success counts, and the IQM as the mean of the middle
50% of the runs' empirical distribution, boundary runs weighted by the fraction of them inside (all in
:mod:`pharmapick.stats`).
"""

from __future__ import annotations

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from pharmapick.stats import bootstrap_ci, iqm, wilson_interval
from pharmapick.validation import OneLineParser, path_problem, path_type

METRICS = (
    "success_rate",
    "success_ci95_low",
    "cornell_accuracy",
    "suction_point_accuracy",
    "mispicks",
    "dispensed_mispicks",
    "caught_mispicks",
    "target_occluded",
)
"""The eval/... scalars read from each run (runs logged before the interlock lack the last three: shown as -)."""


def _read_scalar(run: Path, name: str) -> dict[int, float]:
    out: dict[int, float] = {}
    for path in sorted(run.glob(f"logs/**/scalars/eval/{name}.csv")):
        with open(path) as f:
            for row in csv.reader(f):
                if len(row) == 2:
                    out[int(row[0])] = float(row[1])
    return out


def load_runs(root: Path) -> list[dict]:
    """Every finished or partial run below `root` with its algo, scene, seed and evaluation curves."""
    runs = []
    for cfg_path in sorted(root.glob("**/config.yaml")):
        run = cfg_path.parent
        if not list(run.glob("logs/**/scalars/eval/success_rate.csv")):
            continue
        try:
            cfg = yaml.safe_load(cfg_path.read_text())
            identity = {
                "algo": "_".join(filter(None, (cfg["algo"]["name"], cfg["algo"].get("variant")))),
                "scene": cfg["env"]["scene"]["name"],
                "seed": cfg["seed"],
                # runs written before the trainer keys were named after attempts: total_steps
                "total_attempts": cfg["trainer"].get("total_attempts", cfg["trainer"].get("total_steps")),
            }
            curves = {m: _read_scalar(run, m) for m in METRICS}
            fresh = _read_fresh(run)
        except (yaml.YAMLError, KeyError, TypeError, AttributeError, ValueError) as err:  # ValueError: bad JSON too
            raise ValueError(f"{run} is not a readable pharmapick run ({type(err).__name__}: {err})") from None
        runs.append({"dir": run, **identity, "curves": curves, "fresh": fresh})
    return runs


def _read_fresh(run: Path) -> dict | None:
    path = run / "eval_fresh" / "result.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _fresh_summary(rs: list[dict]) -> dict | None:
    """Fresh final evaluations of a group's runs: per-seed rates, pooled counts, per drug and per reason."""
    fresh = [r["fresh"] for r in rs if r["fresh"] is not None]
    if not fresh:
        return None
    rates = np.array([f["success_rate"] for f in fresh])
    n = sum(f["episodes"] for f in fresh)
    k = round(sum(f["success_rate"] * f["episodes"] for f in fresh))
    lo, hi = bootstrap_ci(rates)
    drugs: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    reasons: dict[str, int] = defaultdict(int)
    for f in fresh:
        for name, row in f.get("per_drug", {}).items():
            drugs[name][0] += row["successes"]
            drugs[name][1] += row["episodes"]
        for reason, count in f.get("reasons", {}).items():
            reasons[reason] += count
    return {
        "runs": len(fresh),
        "episodes_per_run": sorted({f["episodes"] for f in fresh}),
        "per_seed": rates.tolist(),
        "mean": float(rates.mean()),
        "iqm": iqm(rates),
        "low": lo,
        "high": hi,
        "pooled_wilson": list(wilson_interval(k, n)),
        "min_seed_wilson_low": float(min(f["ci95"][0] for f in fresh)),
        "mispicks": int(sum(f["mispicks"] for f in fresh)),
        # results written before the interlock: every wrong pack lifted was dispensed (wrong_drug)
        "dispensed_mispicks": int(sum(f.get("dispensed_mispicks", f["reasons"].get("wrong_drug", 0)) for f in fresh)),
        "caught_mispicks": int(sum(f.get("caught_mispicks", 0) for f in fresh)),
        "target_occluded": int(sum(f.get("target_occluded", 0) for f in fresh)),
        "reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "per_drug": {name: ks / ns for name, (ks, ns) in sorted(drugs.items())},
    }


def attempts_to_target(curve_low: dict[int, float], target: float = 0.95) -> int | None:
    """First evaluation step whose Wilson lower bound reaches `target` (None: never)."""
    for step in sorted(curve_low):
        if curve_low[step] >= target:
            return step
    return None


def summarise(runs: list[dict]) -> dict:
    """Per (algo, scene): curves with bootstrap intervals and the final table row."""
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["algo"], r["scene"])].append(r)
    out = {}
    for (algo, scene), rs in sorted(groups.items()):
        steps = sorted(set.intersection(*(set(r["curves"]["success_rate"]) for r in rs)))
        curve = []
        for s in steps:
            v = np.array([r["curves"]["success_rate"][s] for r in rs])
            lo, hi = bootstrap_ci(v)
            curve.append({"attempts": s, "mean": float(v.mean()), "low": lo, "high": hi})
        final = {}
        for m in METRICS:
            v = np.array([r["curves"][m][max(r["curves"][m])] for r in rs if r["curves"][m]])
            if len(v):
                lo, hi = bootstrap_ci(v)
                final[m] = {"mean": float(v.mean()), "iqm": iqm(v), "low": lo, "high": hi}
        reach = [attempts_to_target(r["curves"]["success_ci95_low"]) for r in rs]
        out[f"{algo}/{scene}"] = {
            "algo": algo,
            "scene": scene,
            "seeds": sorted(r["seed"] for r in rs),
            "curve": curve,
            "final": final,
            "attempts_to_95": reach,
            "fresh": _fresh_summary(rs),
        }
    return out


def plot(summary: dict, path: Path) -> Path:
    """Success rate vs attempts with 95% bootstrap bands (one line per algorithm and scene)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for key, s in summary.items():
        x = [c["attempts"] for c in s["curve"]]
        ax.plot(x, [c["mean"] for c in s["curve"]], label=f"{key} (n={len(s['seeds'])})")
        ax.fill_between(x, [c["low"] for c in s["curve"]], [c["high"] for c in s["curve"]], alpha=0.2)
    ax.axhline(0.95, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("grasp attempts")
    ax.set_ylabel("evaluation success rate")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    return path


def report_markdown(summary: dict, plot_name: str, root: Path) -> str:
    """The comparison report (markdown)."""
    lines = [
        f"# Algorithm comparison: `{root}`",
        "",
        f"![success vs attempts]({plot_name})",
        "",
        "Final evaluation (last evaluation of each run; mean over seeds, IQM, 95% bootstrap interval):",
        "",
        "| algo | scene | seeds | success mean | success IQM | success 95% CI | Cornell acc. | suction-point acc. "
        "| mis-picks (dispensed / caught) | target occluded | attempts to 95% (Wilson low) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary.values():
        f = s["final"]

        def cell(m, key="mean", f=f):
            return f"{f[m][key]:.3f}" if m in f else "-"

        ci = f"[{f['success_rate']['low']:.3f}, {f['success_rate']['high']:.3f}]" if "success_rate" in f else "-"
        reach = ", ".join("never" if r is None else str(r) for r in s["attempts_to_95"])
        lines.append(
            f"| {s['algo']} | {s['scene']} | {len(s['seeds'])} | {cell('success_rate')} | "
            f"{cell('success_rate', 'iqm')} | {ci} | {cell('cornell_accuracy')} | "
            f"{cell('suction_point_accuracy')} | {cell('mispicks')} ({cell('dispensed_mispicks')} / "
            f"{cell('caught_mispicks')}) | {cell('target_occluded')} | {reach} |"
        )
    lines += _fresh_markdown(summary)
    return "\n".join(lines) + "\n"


def _fresh_markdown(summary: dict) -> list[str]:
    rows = [(key, s["fresh"]) for key, s in summary.items() if s.get("fresh")]
    if not rows:
        return []
    lines = [
        "",
        "Fresh evaluation of the final checkpoints (scenes never used in training; mean, IQM and 95% bootstrap "
        "interval over seeds; Wilson interval of all episodes pooled; lowest per-seed Wilson lower bound):",
        "",
        "| algo / scene | seeds x episodes | success mean | IQM | 95% CI | pooled Wilson | min seed Wilson low "
        "| mis-picks (dispensed / caught) | target occluded | failures |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, f in rows:
        fails = ", ".join(f"{r} {c}" for r, c in f["reasons"].items() if r != "success") or "none"
        lines.append(
            f"| {key} | {f['runs']} x {'/'.join(map(str, f['episodes_per_run']))} | {f['mean']:.3f} | {f['iqm']:.3f} "
            f"| [{f['low']:.3f}, {f['high']:.3f}] | [{f['pooled_wilson'][0]:.3f}, {f['pooled_wilson'][1]:.3f}] "
            f"| {f['min_seed_wilson_low']:.3f} | {f['mispicks']} ({f['dispensed_mispicks']} / {f['caught_mispicks']}) "
            f"| {f['target_occluded']} | {fails} |"
        )
    drugs = sorted({d for _, f in rows for d in f["per_drug"]})
    lines += ["", "Per-drug success (fresh evaluations, pooled over seeds):", ""]
    lines.append("| algo / scene | " + " | ".join(drugs) + " |")
    lines.append("|---|" + "---|" * len(drugs))
    for key, f in rows:
        cells = [f"{f['per_drug'][d]:.2f}" if d in f["per_drug"] else "-" for d in drugs]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; bad arguments and a directory without runs are one-line errors (exit status 2)."""
    p = OneLineParser(prog="python -m pharmapick.compare", description=__doc__.splitlines()[0])
    p.add_argument("multirun_dir", type=path_type("dir"))
    p.add_argument(
        "--out", type=path_type("output_dir"), default=None, help="output directory (default: MULTIRUN_DIR/compare)"
    )
    args = p.parse_or_status(argv)
    if isinstance(args, int):
        return args
    out = args.out or args.multirun_dir / "compare"
    try:
        runs = load_runs(args.multirun_dir)
        if not runs:
            raise ValueError(f"no run with evaluation logs under {args.multirun_dir}")
        if path_problem(out, "output_dir") is not None:
            raise ValueError(f"{out}: {path_problem(out, 'output_dir')}")
    except ValueError as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(runs)
    plot(summary, out / "success_vs_attempts.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "report.md").write_text(report_markdown(summary, "success_vs_attempts.png", args.multirun_dir))
    print(json.dumps({"runs": len(runs), "groups": list(summary), "report": str(out / "report.md")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
