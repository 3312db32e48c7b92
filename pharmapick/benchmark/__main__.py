"""``python -m pharmapick.benchmark tiers|run|publish|report``: the benchmark's tiers, their runs and the leaderboard.

- ``tiers``: every tier with its protocol, and whether it can run here (or, in one line, why not).
- ``run TIER --algos ddpg,td3,sac,self_ddpg --seeds 5 [--jobs 2] [--launcher joblib] [override ...]``: a Hydra
  multirun of ``train.py experiment=benchmark/TIER`` over algorithms x seeds, into ``--out/TIER/<algo>_s<seed>``
  (each job trains, then evaluates on the tier's fresh scenes). Launched again, finished runs are kept and cut-off
  ones resume from their last checkpoint. ``--launcher`` is any ``hydra/launcher`` option (joblib: this machine;
  ``slurm``, ``ray_cluster`` or ``ray``: beyond it); extra arguments may be ``logger``, ``recording`` and ``hydra``
  overrides only: anything else would change what an entry measures under its name (rejected; the report also
  leaves out a published run with such overrides).
- ``publish OUT_DIR [--runs docs/benchmark/runs]``: copy each finished run's evaluation scalars, fresh result,
  config and benchmark.json (no checkpoints or MCAP) to the committed results, ``runs/TIER/<algo>_s<seed>``.
- ``report [--runs docs/benchmark/runs] [--out docs]``: ``benchmark.md`` and its PNGs from the committed results
  (:mod:`pharmapick.benchmark.report`).
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

from pharmapick.benchmark import protocol
from pharmapick.resources import config_dir, repository_root
from pharmapick.training.command_line import group_options
from pharmapick.training.progress import schedule
from pharmapick.validation import OneLineParser


def _options(group: str) -> list[str]:
    return group_options(config_dir(), group)


def _tiers(_args) -> int:
    for name in protocol.tier_names():
        problem = protocol.tier_problem(name)
        print(f"{name}: {'ready' if problem is None else 'cannot run yet: ' + problem}")
        if problem is None:
            p = protocol.protocol(protocol.compose_tier(name))
            keys = ("scene", "catalogue", "detector", "randomization", "box_channels", "total_attempts")
            fresh = f", fresh {p['fresh_episodes']} from {p['fresh_seed']}"
            fresh += "".join(f" {k} {p[f'fresh_{k}']}" for k in ("split", "randomization") if p.get(f"fresh_{k}"))
            print("  " + ", ".join(f"{k} {p[k]}" for k in keys) + fresh)
            trained, evaluations = schedule(protocol.compose_tier(name).trainer)
            at = ", ".join(str(n) for n in evaluations)
            print(f"  trains {trained} attempts (whole batches), evaluates after {at}")
        print("  " + protocol.tier_description(name))
    return 0


def sweep_command(args) -> list[str]:
    """The Hydra multirun ``run`` launches (train.py of this checkout)."""
    root = repository_root()
    if root is None:
        raise ValueError("benchmark run needs a pharmapick checkout (train.py beside pharmapick/): clone it")
    algos = list(dict.fromkeys(a for a in args.algos.split(",") if a))  # each once, in order
    unknown = [a for a in algos if a not in _options("algo")]
    if not algos or unknown:
        bad = unknown[0] if unknown else ""
        raise ValueError(f"--algos: unknown algorithm {bad!r}; choose from {_options('algo')}")
    launchers = ["basic", "joblib", *_options("hydra/launcher")]
    if args.launcher not in launchers:
        raise ValueError(f"--launcher {args.launcher!r}: choose from {launchers}")
    fixed = [o for o in args.overrides if protocol.changes_the_run(o)]
    if fixed:
        allowed = ", ".join(f"{p}..." for p in protocol.FREE_PREFIXES)
        raise ValueError(
            f"{fixed[0]!r} changes what tier {args.tier} measures under the entry's name: add a tier file or an algo "
            f"option instead (run takes {allowed} overrides)"
        )
    seeds = ",".join(str(s) for s in range(args.first_seed, args.first_seed + args.seeds))
    cmd = [sys.executable, str(root / "train.py"), "-m", f"experiment=benchmark/{args.tier}"]
    cmd += [f"algo={','.join(algos)}", f"seed={seeds}", "trainer.progress=false"]
    cmd += [f"hydra.sweep.dir={Path(args.out).resolve() / args.tier}"]
    cmd += ["hydra.sweep.subdir=${hydra.runtime.choices.algo}_s${seed}"]
    if args.launcher != "basic":
        cmd += [f"hydra/launcher={args.launcher}"]
    if args.launcher == "joblib":
        cmd += [f"hydra.launcher.n_jobs={args.jobs}"]
    return cmd + list(args.overrides)


def _run(args) -> int:
    problem = protocol.tier_problem(args.tier) if args.tier in protocol.tier_names() else None
    if args.tier not in protocol.tier_names():
        raise ValueError(f"unknown benchmark tier {args.tier!r}; tiers: {', '.join(protocol.tier_names())}")
    if problem is not None:
        raise ValueError(f"tier {args.tier} cannot run yet: {problem}")
    cmd = sweep_command(args)
    print("[benchmark] " + shlex.join(cmd), flush=True)
    if args.dry_run:
        return 0
    return subprocess.call(cmd, cwd=repository_root())


def _publish(args) -> int:
    from pharmapick.benchmark.report import publish

    copied = publish(Path(args.out_dir), Path(args.runs))
    print(f"[benchmark] {len(copied)} finished runs copied to {args.runs}")
    return 0 if copied else 2


def _report(args) -> int:
    from pharmapick.benchmark.report import write_report

    path = write_report(Path(args.runs), Path(args.out))
    print(f"[benchmark] wrote {path}")
    return 0


def parser() -> OneLineParser:
    p = OneLineParser(prog="python -m pharmapick.benchmark", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("tiers", help="the tiers, their protocols, whether each can run here").set_defaults(func=_tiers)
    r = sub.add_parser("run", help="train and evaluate a tier's runs (a Hydra multirun)")
    r.add_argument("tier")
    r.add_argument("--algos", default="ddpg,td3,sac,self_ddpg", help="comma-separated conf/algo options")
    r.add_argument("--seeds", type=int, default=5, help="seeds per algorithm (5: the leaderboard's minimum)")
    r.add_argument("--first-seed", type=int, default=0)
    r.add_argument("--out", default="outputs/benchmark", help="runs go to OUT/TIER/<algo>_s<seed>")
    r.add_argument("--launcher", default="joblib", help="a hydra/launcher option (basic: one job at a time)")
    r.add_argument("--jobs", type=int, default=2, help="joblib: jobs at a time (one core each)")
    r.add_argument("--dry-run", action="store_true", help="print the multirun command only")
    r.add_argument("overrides", nargs="*", help="logger, recording or hydra overrides (e.g. logger=wandb)")
    r.set_defaults(func=_run)
    pub = sub.add_parser("publish", help="copy finished runs' results (no checkpoints) to the committed results")
    pub.add_argument("out_dir", help="a run's --out directory (OUT/TIER/<algo>_s<seed>)")
    pub.add_argument("--runs", default="docs/benchmark/runs")
    pub.set_defaults(func=_publish)
    rep = sub.add_parser("report", help="write benchmark.md and its PNGs from the committed results")
    rep.add_argument("--runs", default="docs/benchmark/runs")
    rep.add_argument("--out", default="docs")
    rep.set_defaults(func=_report)
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; bad input is a one-line error and exit status 2."""
    cli = parser()
    args, extra = cli.parse_known_args(argv)
    # `run TIER --algos A logger=wandb`: overrides after the options are overrides too (argparse took the
    # positional list at TIER already)
    if extra and getattr(args, "func", None) is _run and all("=" in e and not e.startswith("-") for e in extra):
        args.overrides, extra = [*args.overrides, *extra], []
    if extra:
        cli.error(f"unrecognized arguments: {' '.join(extra)}")
    for name in ("seeds", "jobs"):
        if getattr(args, name, 1) < 1:
            print(f"error: --{name} must be >= 1", file=sys.stderr)
            return 2
    try:
        return args.func(args)
    except ValueError as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
