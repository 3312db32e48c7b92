"""A benchmark tier's protocol: its config (``conf/experiment/benchmark/<tier>.yaml``), whether it can run here, and
the fresh evaluation every run of it ends with.

A tier fixes the scene, catalogue, sensing, detector, budget (``trainer.total_attempts``), the periodic evaluations
and the fresh evaluation (``benchmark.fresh_episodes`` scenes from ``benchmark.fresh_seed`` on, optionally another
catalogue split). Each run of a tier is a plain ``train.py`` job; when ``benchmark.tier`` is set, train.py calls
:func:`fresh_evaluation` after training, so a launcher that runs the jobs elsewhere (joblib, Ray, SLURM) runs the
evaluation there too. The run directory then holds ``eval_fresh/result.json`` (``python -m pharmapick.evaluate``'s
report) and ``benchmark.json`` (the protocol, wall-clock times and throughput), written whole.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

from pharmapick.resources import config_dir
from pharmapick.training.config import benchmark_tiers

TIER_GROUP = "experiment/benchmark"
RUN_KEYS = ("experiment", "algo", "seed", "trainer.progress")
"""The overrides ``benchmark run`` itself gives each job."""
FREE_PREFIXES = ("logger", "recording", "hydra")
"""Overrides a user may add to a benchmark run: they change where results go, not what is measured."""


def override_key(override: str) -> str:
    """``key`` of ``[+~]key=value``."""
    return override.lstrip("+~").split("=", 1)[0]


def changes_the_run(override: str) -> bool:
    """Whether ``override`` changes what a tier's run measures (anything but the run's own keys and the free ones)."""
    key = override_key(override)
    return key not in RUN_KEYS and not key.startswith(FREE_PREFIXES)


def tier_names() -> list[str]:
    """The tiers shipped in ``conf/experiment/benchmark/``, sorted."""
    return list(benchmark_tiers())


def tier_description(name: str) -> str:
    """The tier file's leading comment, joined into one paragraph."""
    lines = (config_dir() / TIER_GROUP / f"{name}.yaml").read_text().splitlines()
    text = [ln.lstrip("# ").rstrip() for ln in lines if ln.startswith("#") and "@package" not in ln]
    return " ".join(t for t in text if t)


def compose_tier(name: str, overrides: list[str] = ()):
    """The TrainConfig a run of tier ``name`` trains with (``overrides`` on top, e.g. ``algo=td3``)."""
    from pharmapick.training.config import compose_config

    if name not in tier_names():
        raise ValueError(f"unknown benchmark tier {name!r}; tiers: {', '.join(tier_names())}")
    return compose_config([f"experiment=benchmark/{name}", *overrides])


def tier_problem(name: str) -> str | None:
    """Why tier ``name`` cannot run on this checkout, in one line (None: it can): its config must pass the same
    checks as train.py's (the schema's ranges and files, such as the learned detector's weights; the packages and
    services the run needs: :func:`~pharmapick.training.setup_checks.preflight`)."""
    from pharmapick.training.setup_checks import preflight
    from pharmapick.validation import require_valid

    try:
        cfg = compose_tier(name)
        require_valid(cfg)
        preflight(cfg)
    except Exception as err:  # noqa: BLE001 -- whatever stops the tier is its one-line reason
        return " ".join(str(err).split()) or type(err).__name__
    return None


def protocol(cfg) -> dict:
    """What a tier fixes, as recorded beside each run and printed by ``benchmark tiers``."""
    t = cfg.trainer
    return {
        **asdict(cfg.benchmark),
        "scene": cfg.env.scene.name,
        "catalogue": f"{cfg.catalogue.source}/{cfg.catalogue.split}",
        "detector": cfg.perception.detector.name,
        "randomization": cfg.env.randomization.name,
        "box_channels": cfg.perception.box_channels,
        "total_attempts": t.total_attempts,
        "eval_every": t.eval_every,
        "eval_episodes": t.eval_episodes,
        "eval_seed": t.eval_seed,
    }


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")  # whole or not at all
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def fresh_evaluation(cfg, run_dir: str | Path, entry: str, train_wall_s: float) -> dict:
    """Evaluate the run's final checkpoint on the tier's fresh scenes (``RUN/eval_fresh/result.json``) and write
    ``RUN/benchmark.json``; returns the evaluation's report. ``entry``: the leaderboard's name for the run (its
    ``algo`` option, e.g. ``self_ddpg_gaussian``); ``train_wall_s``: this launch's training time.

    A fresh result is reused only for the same checkpoint, episodes, first seed and split (a finished job launched
    again); any other is moved aside, never written over. benchmark.json is written before the evaluation starts, so
    a job cut off during it keeps the training time of the launch that trained (a relaunch that only evaluates does
    not replace it; a run resumed mid-training records its last launch's time)."""
    from pharmapick.analysis.evaluate import main as evaluate_main

    run_dir = Path(run_dir)
    b = cfg.benchmark
    checkpoint = (run_dir / "checkpoints" / "last").resolve().name
    path = run_dir / "benchmark.json"
    record = json.loads(path.read_text()) if path.is_file() else {}
    if record.get("checkpoint") != checkpoint:  # this launch trained the checkpoint evaluated
        record.update({"checkpoint": checkpoint, "train_wall_s": round(train_wall_s, 1)})
    record.update({"tier": b.tier, "entry": entry, "seed": cfg.seed, "protocol": protocol(cfg)})
    _write_json(path, record)
    out = run_dir / "eval_fresh"
    result_path = out / "result.json"
    key = {"checkpoint": checkpoint, "episodes": b.fresh_episodes, "first_seed": b.fresh_seed, "split": b.fresh_split}
    if b.fresh_randomization:
        key["randomization"] = b.fresh_randomization
    if not result_path.is_file() or record.get("fresh_key") != key:
        if result_path.is_file():  # another protocol's or checkpoint's result: kept beside, never written over
            result_path.replace(out / f"result.{time.strftime('%Y%m%d-%H%M%S')}.json")
        argv = [f"checkpoint={run_dir}", f"episodes={b.fresh_episodes}", f"seed={b.fresh_seed}", f"out={out}"]
        argv += ["recording.mode=off", *([f"catalogue.split={b.fresh_split}"] if b.fresh_split else [])]
        argv += [f"randomization={b.fresh_randomization}"] if b.fresh_randomization else []
        start = time.perf_counter()
        if evaluate_main(argv) != 0:
            raise RuntimeError(f"the fresh evaluation of {run_dir} failed (its message is above)")
        record.update({"fresh_key": key, "fresh_wall_s": round(time.perf_counter() - start, 1)})
    done = json.loads(result_path.read_text())
    record["fresh_success_rate"] = done["success_rate"]
    if done.get("requests"):
        record["fresh_fulfilled_rate"] = done["fulfilled_rate"]
    _write_json(path, record)
    return done
