"""Evaluate a checkpoint: ``python -m pharmapick.evaluate checkpoint=PATH env=SCENE episodes=N [key=value ...]``.

The checkpoint's own training config is the base (same algorithm and networks); the remaining arguments are
the same overrides train.py takes (groups such as ``env=clutter`` or ``detector=depth``, dotted keys such as
``env.scene.x_range=[-0.16,0.16]``), which is how drugs and poses unseen in training are evaluated
(``env=multi_drug_heldout``: a held-out catalogue on wider pose ranges). Prints one JSON line with ``success_rate``,
``ci95``, ``mispicks`` (wrong packs lifted) with ``dispensed_mispicks`` (of them, dispensed) and ``caught_mispicks``
(caught by the interlock and put back), the faults per kind (``faults_seen``: with ``faults=standard``) and the success
of the attempts no fault touched (``unfaulted_success_rate``), ``target_occluded`` (requested drug too covered to
attempt), ``cornell_accuracy``, ``suction_point_accuracy``, ``attempts_per_s`` (``workers=N``: the episodes run in N
processes, with the same results)
and writes the episodes to ``<out>/episodes.mcap`` (default: a new ``<checkpoint>/../../eval/<time>``; every attempt,
or none with ``recording.mode=off``) and the report to ``<out>/result.json``.
"""

from __future__ import annotations

import contextlib
import json
import re
import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import yaml
from omegaconf import OmegaConf

from pharmapick.resources import config_dir
from pharmapick.validation import asks_for_help, require_valid, setting

GROUPS = ("algo", "env", "catalogue", "robot", "noise", "detector", "randomization", "faults", "logger")


@dataclass
class CheckpointArgs:
    """The arguments of ``evaluate`` and ``diagnose`` themselves; every other argument is a train.py override."""

    checkpoint: str | None = setting(None, path="exists")
    """A checkpoint, or a run directory (its checkpoints/last); required."""
    episodes: int | None = setting(None, ge=1)
    """Evaluation attempts; None: the checkpoint config's trainer.eval_episodes (diagnose: 200)."""
    seed: int | None = setting(None, ge=0)
    """First evaluation seed; None: the checkpoint config's trainer.eval_seed."""
    out: str | None = setting(None, path="output_dir")
    """Directory for episodes.mcap and result.json (evaluate); None: <checkpoint>/../../eval/<time>."""
    workers: int = setting(0, ge=0)
    """evaluate: processes that run the episodes (0: this process); the same results, in episode order."""


def _split_args(argv: list[str]) -> tuple[dict, list[str]]:
    own, rest = {}, []
    names = {f.name for f in fields(CheckpointArgs)}
    for a in argv:
        key = a.split("=", 1)[0]
        if key in names and "=" in a:
            own[key] = a.split("=", 1)[1]
        else:
            rest.append(a)
    return own, rest


def parse_own(own: dict) -> CheckpointArgs:
    """The command's own ``key=value`` arguments, typed and checked (a one-line ValueError when one is bad)."""
    from omegaconf.errors import OmegaConfBaseException

    from pharmapick.training.command_line import one_line_error

    node = OmegaConf.structured(CheckpointArgs)
    for key, value in own.items():
        try:
            node = OmegaConf.merge(node, OmegaConf.from_dotlist([f"{key}={value}"]))
        except OmegaConfBaseException as err:
            raise ValueError(f"{key}={value}: {one_line_error(err)}") from None
    args = OmegaConf.to_object(node)
    if args.checkpoint is None:
        raise ValueError("checkpoint=PATH is required (a checkpoint directory or a run directory)")
    require_valid(args)
    return args


def build_config(meta: dict, overrides: list[str]):
    """The checkpoint's TrainConfig with group and dotted-key overrides applied (validated by the schema)."""
    from omegaconf.errors import OmegaConfBaseException

    from pharmapick.agents import algorithm
    from pharmapick.training.command_line import did_you_mean, one_line_error
    from pharmapick.training.config import TrainConfig

    saved = meta["config"]
    if saved.get("trainer", {}).get("device") == "cuda":  # a cuda learner's run, read anywhere (evaluation is on CPU)
        saved = {**saved, "trainer": {**saved["trainer"], "device": "auto"}}
    algo_cls = algorithm(saved["algo"]["name"]).config_class  # the algo node is typed by its algorithm
    cfg = OmegaConf.merge(OmegaConf.structured(TrainConfig), {k: v for k, v in saved.items() if k != "algo"})
    cfg.algo = OmegaConf.merge(OmegaConf.structured(algo_cls), saved["algo"])
    for o in overrides:
        if "=" not in o:
            raise ValueError(f"override {o!r} is not key=value")
        key, value = o.split("=", 1)
        if key == "algo":
            raise ValueError(f"algo={value}: the algorithm is the checkpoint's ({cfg.algo.name}); override its keys")
        if key in GROUPS:
            path = config_dir() / key / f"{value}.yaml"
            if not path.is_file():
                valid = ", ".join(sorted(p.stem for p in path.parent.glob("*.yaml")))
                raise ValueError(f"{key}={value}: unknown option; valid: {valid}")
            node = OmegaConf.create(yaml.safe_load(path.read_text()) or {})
            if key == "randomization":  # a preset replaces the ranges whole: none of the training's stay behind
                from pharmapick.sim.randomization import RandomizationConfig

                cfg.env.randomization = OmegaConf.merge(OmegaConf.structured(RandomizationConfig), node)
                continue
            if key == "faults":  # likewise the fault rates
                from pharmapick.sim.faults import FaultsConfig

                cfg.env.faults = OmegaConf.merge(OmegaConf.structured(FaultsConfig), node)
                continue
            if key == "env":  # a scene file replaces the scene and catalogue (no stale fields from training)
                from pharmapick.sim.scenes import SceneConfig

                cfg.env.scene = OmegaConf.structured(SceneConfig)
                cfg.env.catalogue = None
            # the noise and detector groups live at algo.noise and perception.detector
            target = {"noise": cfg.algo, "detector": cfg.perception}.get(key, cfg)
            target[key] = OmegaConf.merge(target[key], node)
        else:
            try:
                OmegaConf.update(cfg, key, _override_value(o), merge=True)  # typed and checked by the schema
            except OmegaConfBaseException as err:
                message = one_line_error(err)
                hint = did_you_mean(key, cfg) if re.search(r"Key '[^']+' not in", message) else ""
                raise ValueError(f"{o}: {message}{hint}") from None
    return OmegaConf.to_object(cfg)


def _override_value(override: str):
    """An override's value as train.py (Hydra's override grammar) reads it: ``recording.mode=off`` is the string
    ``off`` (YAML 1.1, which ``OmegaConf.from_dotlist`` follows, makes it False), lists and numbers are typed."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import OverrideParseException

    try:
        (parsed,) = OverridesParser.create().parse_overrides([override])
    except OverrideParseException as err:
        raise ValueError(f"{override}: {' '.join(str(err).split())}") from None
    return parsed.value()


@dataclass
class CheckpointJob:
    """What a checkpoint command line resolves to (``evaluate``, ``diagnose``)."""

    own: dict
    """This command's own arguments (checkpoint, episodes, out, seed, workers)."""
    overrides: list[str]
    """The train.py overrides applied on top of the checkpoint's config."""
    state: dict
    meta: dict
    ckpt_dir: Path
    cfg: object
    """The resolved TrainConfig."""
    episodes: int
    first_seed: int
    workers: int = 0
    """evaluate's episode processes (0: in this process)."""


def checkpoint_job(argv: list[str], default_episodes: int | None = None) -> CheckpointJob:
    """Parse ``checkpoint=PATH [episodes=N] [seed=S] [out=DIR] [overrides]`` and load the checkpoint and its
    config; bad input raises ValueError with a one-line message. ``default_episodes`` None: the config's own."""
    from omegaconf.errors import OmegaConfBaseException

    from pharmapick.training.checkpoint import CheckpointError, load_checkpoint
    from pharmapick.training.command_line import one_line_error

    own, overrides = _split_args(argv)
    args = parse_own(own)  # before reading the checkpoint
    try:
        state, meta, ckpt_dir = load_checkpoint(args.checkpoint)
        cfg = build_config(meta, overrides)
    except CheckpointError as err:
        raise ValueError(str(err)) from err
    except OmegaConfBaseException as err:  # an unknown key or a wrongly typed value, in an override or the checkpoint
        raise ValueError(one_line_error(err)) from err
    require_valid(replace(cfg, resume=None))  # the merged config, as train.py checks it (evaluation never resumes)
    default = cfg.trainer.eval_episodes if default_episodes is None else default_episodes
    episodes = default if args.episodes is None else args.episodes
    first_seed = cfg.trainer.eval_seed if args.seed is None else args.seed
    return CheckpointJob(own, overrides, state, meta, ckpt_dir, cfg, episodes, first_seed, args.workers)


def trained_agent(job: CheckpointJob, env):
    """The checkpoint's agent, built on ``env``'s specs with the job's config."""
    from pharmapick.training.factories import make_training_agent

    agent = make_training_agent(job.cfg, env)
    agent.load_state_dict(job.state["agent"])
    return agent


def _new_eval_dir(root: Path) -> Path:
    """A fresh ``root/<time>`` directory, created here: a second evaluation started in the same second gets
    ``<time>-2`` (and so on) instead of writing over the first one's files."""
    root.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    n = 1
    while True:
        path = root / (stamp if n == 1 else f"{stamp}-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            n += 1


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; bad input is a one-line error and exit status 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if asks_for_help(argv, __doc__):
        return 0
    try:
        job = checkpoint_job(argv)
    except ValueError as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    import torch
    from tqdm import tqdm

    from pharmapick.recording import EpisodeRecorder
    from pharmapick.training.episode_records import eval_recorder
    from pharmapick.training.eval_workers import EvalWorkers
    from pharmapick.training.evaluation import evaluate
    from pharmapick.training.factories import make_eval_policy, make_pick_env

    own, overrides, meta, ckpt_dir, cfg = job.own, job.overrides, job.meta, job.ckpt_dir, job.cfg
    episodes, first_seed = job.episodes, job.first_seed
    if "out" in own:  # an earlier evaluation's files are never written over
        written = ("result.json",) if cfg.recording.mode == "off" else ("result.json", "episodes.mcap")
        taken = [name for name in written if (Path(own["out"]) / name).is_file()]
        if taken:
            held = " and ".join(taken)
            print(f"error: out={own['out']} already holds {held}: pass a new out= directory", file=sys.stderr)
            return 2
    torch.set_num_threads(1)
    try:  # what the checkpoint's config cannot build on this scene (e.g. detector weights of another catalogue)
        env = make_pick_env(cfg, seed=first_seed, selection="first", evaluation=True)
    except ValueError as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    agent = trained_agent(job, env)
    policy = make_eval_policy(agent)
    out_dir = Path(own["out"]) if "out" in own else _new_eval_dir(ckpt_dir.parent.parent / "eval")
    out_dir.mkdir(parents=True, exist_ok=True)
    print(f"[pharmapick] evaluating {episodes} episodes; files go to {out_dir}", file=sys.stderr)
    mcap = out_dir / "episodes.mcap" if cfg.recording.mode != "off" else None  # every other mode: all attempts
    try:
        meta_rec = {"checkpoint": str(ckpt_dir), "overrides": overrides, "config": json.dumps(meta["config"])}
        n = job.workers
        with contextlib.ExitStack() as stack:
            pool = stack.enter_context(EvalWorkers(cfg, agent, n, env_seed=first_seed)) if n else None
            rec = (
                stack.enter_context(
                    EpisodeRecorder(mcap, metadata=meta_rec, mode="all", image_format=cfg.recording.image_format)
                )
                if mcap
                else None
            )
            step, catalogue = int(meta.get("step", 0)), env.base_env.catalogue
            record = eval_recorder(rec, step=step, catalogue=catalogue, scene=cfg.env.scene.name)
            # a progress bar on stderr (stdout stays the one JSON line); off where stderr is not a terminal
            bar = stack.enter_context(
                tqdm(total=episodes, desc="evaluate", unit="episode", file=sys.stderr, disable=None)
            )

            def on_episode(i, td):
                if record is not None:
                    record(i, td)
                bar.update(1)

            result = evaluate(policy, env, episodes, first_seed, on_episode, pool)  # each attempt written as it ends
    finally:
        env.close()
    m = result.metrics()
    report = {
        "checkpoint": str(ckpt_dir),
        "algo": cfg.algo.name,
        "scene": cfg.env.scene.name,
        "episodes": result.episodes,
        "first_seed": first_seed,
        "success_rate": m["eval/success_rate"],
        "ci95": [m["eval/success_ci95_low"], m["eval/success_ci95_high"]],
        "mispicks": result.mispicks,
        "dispensed_mispicks": result.dispensed_mispicks,
        "caught_mispicks": result.caught_mispicks,
        "target_occluded": result.target_occluded,
        "interlock": cfg.env.criteria.interlock,
        "randomization": cfg.env.randomization.name,
        "faults": cfg.env.faults.name,
        "faults_seen": result.faults,  # per fault: attempts it bit, the cell noticed, it ended, still succeeded
        "unfaulted_attempts": result.unfaulted[0],
        "unfaulted_success_rate": round(m["eval/unfaulted_success_rate"], 4),
        "unfaulted_ci95": [m["eval/unfaulted_success_ci95_low"], m["eval/unfaulted_success_ci95_high"]],
        "told_camera_error_mm": round(m["eval/told_camera_error_mm"], 3),
        "told_camera_error_deg": round(m["eval/told_camera_error_deg"], 4),
        "cornell_accuracy": m["eval/cornell_accuracy"],
        "suction_point_accuracy": m["eval/suction_point_accuracy"],
        "attempts_per_s": m["time/eval_attempts_per_s"],
        "reasons": result.reasons,
        "requests": result.requests.requests,  # a request gets up to env.scene.motions_per_request attempts
        "fulfilled_rate": m["eval/fulfilled_rate"],
        "fulfilled_ci95": [m["eval/fulfilled_ci95_low"], m["eval/fulfilled_ci95_high"]],
        "motions_per_fulfilled": round(m["eval/motions_per_fulfilled"], 3),
        "robot_s_per_fulfilled": round(m["eval/robot_s_per_fulfilled"], 3),  # simulated motion, travel not simulated
        "requests_open_at_end": int(result.requests.open > 0),
        **(
            {  # printed codes: first expiry first out, and expired packs (never dispensed)
                "catalogue": f"{cfg.catalogue.source}/{cfg.catalogue.split}",
                "fefo_rate": m.get("eval/fefo_rate"),
                "fefo_applicable": int(m["eval/fefo_applicable"]),
                "fefo_code_hidden": int(m["eval/fefo_code_hidden"]),
                "expired_dispensed": int(m["eval/expired_dispensed"]),
            }
            if result.stock
            else {}
        ),
        "per_drug": {
            name: {**row, "success_rate": round(row["successes"] / row["episodes"], 4)}
            for name, row in result.per_drug.items()
        },
        "mcap": str(mcap) if mcap else None,
    }
    tmp = out_dir / "result.json.tmp"  # whole or not at all: a reader never sees half a report
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(out_dir / "result.json")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
