"""Every command line against a table of bad inputs: each is a short error (exit status 2, at most 3 lines of
stdout + stderr, no traceback) and writes nothing. Most rows call the command's own ``main`` (the same code path as
the console script); a few run the real processes to see the exit status and the run directory that stays unmade.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest

from pharmapick.agents import algo_config
from pharmapick.analysis import compare, diagnose, evaluate, replay
from pharmapick.bench import __main__ as bench
from pharmapick.training.checkpoint import save_checkpoint
from pharmapick.training.command_line import validate_or_exit
from pharmapick.training.config import TrainConfig
from pharmapick.training.resume import Counters, run_identity

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 3


def _train(argv: list[str]) -> int:
    """train.py up to Hydra: the pre-check exits 2 on bad input; 0 means it would have started a run."""
    validate_or_exit(argv, ROOT / "conf")
    return 0


CLIS = {
    "train": _train,
    "evaluate": evaluate.main,
    "diagnose": diagnose.main,
    "replay": replay.main,
    "compare": compare.main,
    "bench": bench.main,
}

# (cli, arguments, what the one error line says); {ws} is the workspace below, {ckpt} its checkpointed run.
BAD = [
    # train.py: ranges and choices of the schema
    ("train", "trainer.total_attempts=-5", "trainer.total_attempts=-5: must be >= 1"),
    ("train", "trainer.batch_size=0", "trainer.batch_size=0: must be >= 1"),
    ("train", "trainer.warmup_attempts=-1", "trainer.warmup_attempts=-1: must be >= 0"),
    ("train", "trainer.eval_episodes=0", "trainer.eval_episodes=0: must be >= 1"),
    ("train", "trainer.threads=0", "trainer.threads=0: must be >= 1"),
    ("train", "trainer.device=tpu", "trainer.device=tpu: must be one of auto, cpu, cuda"),
    ("train", "seed=-1", "seed=-1: must be >= 0"),
    ("train", "algo.gamma=1.5", "algo.gamma=1.5: must be in [0, 1]"),
    ("train", "algo.tau=0", "algo.tau=0.0: must be in (0, 1]"),
    ("train", "algo.gamma=inf", "algo.gamma=inf: must be a finite number"),
    ("train", "algo.optim.lr_actor=-0.001", "algo.optim.lr_actor=-0.001: must be > 0"),
    ("train", "algo.optim.betas=[0.9]", "algo.optim.betas=[0.9]: must have 2 entries"),
    ("train", "algo.refine_samples=-1", "algo.refine_samples=-1: must be >= 0"),
    ("train", "algo.loss_function=huber", "algo.loss_function=huber: must be one of l1, l2, smooth_l1"),
    ("train", "algo.network.input_pool=3", "algo.network.input_pool=3: must be a power of two"),
    ("train", "algo.network.conv_channels=[8,0]", "algo.network.conv_channels=[8,0]: every entry must be >= 1"),
    ("train", "algo.noise.kind=brownian", "algo.noise.kind=brownian: must be one of none, gaussian, ou"),
    ("train", "algo.noise.param_alpha=0.9", "algo.noise.param_alpha=0.9: must be > 1"),
    ("train", "algo=td3 algo.policy_delay=0", "algo.policy_delay=0: must be >= 1"),
    ("train", "robot.name=ur5", "robot.name=ur5: must be one of gantry, panda"),
    ("train", "logger.backend=mlflow", "logger.backend=mlflow: must be one of csv, tensorboard, wandb"),
    ("train", "logger.wandb_mode=loud", "logger.wandb_mode=loud: must be one of offline, online, disabled"),
    ("train", "recording.mode=sometimes", "recording.mode=sometimes: must be one of all, every_n, eval_only, off"),
    ("train", "recording.every=0", "recording.every=0: must be >= 1"),
    ("train", "env.codes=true", "env.codes=true: needs a catalogue whose drugs all have a GTIN and lots"),
    ("train", "checkpoint.keep=0", "checkpoint.keep=0: must be >= 1"),
    ("train", "collector.workers=0", "collector.workers=0: must be >= 1"),
    ("train", "collector.backend=spark", "collector.backend=spark: must be one of mp, ray"),
    ("train", "collector.ray_address=auto", "collector.ray_address=auto: needs collector.backend=ray"),
    (
        "train",
        "collector.backend=ray collector.workers=3",
        "trainer.attempts_per_batch=16: must be a multiple of collector.workers (3) with collector.backend=ray",
    ),
    (
        "train",
        "collector.backend=ray collector.ray_address=127.0.0.1:9",
        "collector.ray_address=127.0.0.1:9: no Ray cluster at 127.0.0.1:9 (connection refused within 30 s)",
    ),
    ("train", "collector.backend=ray collector.ray_address=auto", "collector.ray_address=auto: no Ray cluster runs"),
    ("train", "collector.backend=ray collector.ray_address=nohost", "collector.ray_address=nohost: expected host:port"),
    ("train", "collector.ray_timeout_s=0", "collector.ray_timeout_s=0.0: must be > 0"),
    ("train", "buffer.capacity=0", "buffer.capacity=0: must be >= 1"),
    ("train", "env.camera_width=8", "env.camera_width=8: must be in [16, 2048]"),
    ("train", "env.camera_width=4096", "env.camera_width=4096: must be in [16, 2048]"),
    ("train", "env.segmentation=fuzzy", "env.segmentation=fuzzy: must be one of auto, geometric, render, none"),
    ("train", "env.scene.n_boxes=0", "env.scene.n_boxes=0: must be >= 1"),
    ("train", "env.scene.layout=pile", "env.scene.layout=pile: must be one of scatter, clutter"),
    ("train", "env.scene.x_range=[0.1,-0.1]", "env.scene.x_range=[0.1,-0.1]: must be [low, high] with low <= high"),
    ("train", "env.scene.stack_fraction=1.5", "env.scene.stack_fraction=1.5: must be in [0, 1]"),
    ("train", "env.criteria.max_tilt_deg=90", "env.criteria.max_tilt_deg=90.0: must be in (0, 90)"),
    ("train", "perception.detector.miss_prob=1.5", "perception.detector.miss_prob=1.5: must be in [0, 1]"),
    ("train", "perception.detector.name=yolo", "perception.detector.name=yolo: must be one of oracle, depth, learned"),
    ("train", "perception.detector.weights=w.txt", "perception.detector.weights=w.txt: must end in .pt"),
    ("train", "detector=learned perception.detector.weights=no.pt", "detector.weights=no.pt: does not exist"),
    ("train", "perception.selection=best", "perception.selection=best: must be one of random, first"),
    ("train", "perception.footprint_scale=0", "perception.footprint_scale=0.0: must be in (0, 1]"),
    # train.py: rules between fields
    ("train", "trainer.batch_size=512 buffer.capacity=256", "trainer.batch_size=512: must be <= buffer.capacity (256)"),
    ("train", "perception.crop_size=300", "perception.crop_size=300: must fit the camera: <= 256 (256x256)"),
    ("train", "perception.crop_size=8", "perception.crop_size=8: must be >= 16"),
    ("train", "perception.crop_pool=3", "perception.crop_pool=3: must be a positive divisor of crop_size (64)"),
    ("train", "detector=oracle env.segmentation=none", "env.segmentation=none: the oracle detector needs geometric or"),
    ("train", "env.randomization.rgb_noise=-2", "env.randomization.rgb_noise=-2.0: must be in [0, 50]"),
    ("train", "env.randomization.exposure=[1.2,0.8]", "env.randomization.exposure=[1.2,0.8]: must be [low, high]"),
    ("train", "env.randomization.calibration=cam.txt", "env.randomization.calibration=cam.txt: must be one of truth"),
    ("train", "randomization=foggy", "randomization=foggy: unknown option; valid: none, shifted, standard"),
    ("train", "env.scene.n_boxes=11", "env.scene.n_boxes=11: must be <= 10, the distinct drugs available"),
    ("train", "env.scene.drugs=[unobtainium]", "env.scene.drugs=[unobtainium]: unknown drug 'unobtainium'"),
    ("train", "env.criteria.min_lift=0.09", "env.criteria.lift_height=0.1: must be >= min_lift + 0.02 m (0.11)"),
    ("train", "algo.noise.param_sigma_init=5", "algo.noise.param_sigma_init=5.0: must be in [param_sigma_min, "),
    ("train", "algo=sac noise=gaussian", "algo.noise.kind=gaussian: noise 'gaussian' is not valid with algo 'sac'"),
    ("train", "algo=sac algo.eval_networks=target", "eval_networks=target is not available for sac"),
    ("train", "algo.name=td3", "algo.name=td3: not the algorithm of a SelfDDPGConfig"),
    # train.py: groups, keys, types, sweeps, paths
    (
        "train",
        "algo=ppo",
        "algo=ppo: unknown option; valid: ddpg, ddpg_online, redq, sac, self_ddpg, self_ddpg_gaussian, "
        "self_ddpg_joint_encoder, self_ddpg_paper, self_ddpg_tuned, td3",
    ),
    ("train", "robot=ur5", "robot=ur5: unknown option; valid: gantry, panda"),
    ("train", "-m algo=ddpg,ppo", "algo=ppo: unknown option"),
    ("train", "-m trainer.batch_size=8,0", "trainer.batch_size=0: must be >= 1"),
    ("train", "-m seed=range(-1,2)", "seed=-1: must be >= 0"),
    ("train", "trainer.batch_size=8,16", "trainer.batch_size=8,16: several values need --multirun (-m)"),
    ("train", "trainer.batch_size=abc", "could not be converted to Integer"),
    ("train", "foo.bar=1", "Key 'foo' not in 'TrainConfig'"),
    (
        "train",
        "interlock=false",
        "Key 'interlock' not in 'TrainConfig' (python train.py --help lists every key) (did you",
    ),
    ("train", "crop_size=32", "(did you mean perception.crop_size?)"),
    ("train", "+trainer.speed=2", "trainer.speed=2: unknown key; TrainerConfig has total_attempts"),
    ("train", "trainer", "Error parsing override 'trainer'"),
    ("train", "resume=/no/such/checkpoint", "resume=/no/such/checkpoint: does not exist"),
    ("train", "resume={ws}/empty", "is not a checkpoint nor a run directory"),
    ("train", "hydra.run.dir={ws}/a_file.txt", "hydra.run.dir={ws}/a_file.txt: exists and is not a directory"),
    # evaluate / diagnose: their own arguments, then the checkpoint's config with the overrides
    ("evaluate", "episodes=3", "checkpoint=PATH is required"),
    ("evaluate", "checkpoint=/no/such/run", "checkpoint=/no/such/run: does not exist"),
    ("evaluate", "checkpoint={ws}/empty", "is not a checkpoint nor a run directory"),
    ("evaluate", "checkpoint={ckpt} episodes=0", "episodes=0: must be >= 1"),
    ("evaluate", "checkpoint={ckpt} episodes=many", "episodes=many: Value 'many' of type 'str' could not be"),
    ("evaluate", "checkpoint={ckpt} seed=-1", "seed=-1: must be >= 0"),
    ("evaluate", "checkpoint={ckpt} out={ws}/a_file.txt", "out={ws}/a_file.txt: exists and is not a directory"),
    ("evaluate", "checkpoint={ckpt} perception.crop_size=512", "perception.crop_size=512: must fit the camera"),
    ("evaluate", "checkpoint={ckpt} perception.crop_size=big", "perception.crop_size=big: Value 'big'"),
    ("evaluate", "checkpoint={ckpt} algo.eval_networks=best", "algo.eval_networks=best: must be one of online"),
    ("evaluate", "checkpoint={ckpt} env=kitchen", "env=kitchen: unknown option"),
    ("evaluate", "checkpoint={ckpt} algo=td3", "algo=td3: the algorithm is the checkpoint's"),
    ("evaluate", "checkpoint={ckpt} foo.bar=1", "Key 'foo' not in 'TrainConfig'"),
    ("evaluate", "checkpoint={ckpt} interlock=false", "(did you mean env.criteria.interlock?)"),
    ("evaluate", "checkpoint={ckpt} recording.mode=never", "recording.mode=never: must be one of"),
    ("evaluate", "checkpoint={ckpt} detector=oracle env.segmentation=none", "the oracle detector needs"),
    ("diagnose", "checkpoint={ckpt} table=maybe", "table=maybe: must be one of true, false"),
    ("diagnose", "checkpoint={ckpt} episodes=-2", "episodes=-2: must be >= 1"),
    # replay
    ("replay", "{ws}/missing.mcap", "argument path: {ws}/missing.mcap: does not exist"),
    ("replay", "{ws}/a_file.txt", "is not an MCAP file"),
    ("replay", "{ckpt} --window 0", "argument --window: 0: must be >= 1"),
    ("replay", "{ckpt} --max-frames -1", "argument --max-frames: -1: must be >= 1"),
    ("replay", "{ckpt} --plot {ws}/curve.jpg", "argument --plot: {ws}/curve.jpg: must end in .png"),
    ("replay", "{ckpt} --plot {ws}/empty", "must end in .png"),
    ("replay", "{ckpt} --frames {ws}/a_file.txt", "argument --frames: {ws}/a_file.txt: exists and is not a"),
    ("replay", "{ckpt} --speed 2", "unrecognized arguments: --speed 2"),
    ("replay", "{ckpt} --where reason", "argument --where: 'reason': expected FIELD=VALUE[,VALUE...]"),
    ("replay", "{ckpt} --where reason=", "argument --where: 'reason=': expected FIELD=VALUE[,VALUE...]"),
    ("replay", "{ckpt} --where colour=red", "unknown field 'colour'; valid: reason, drug, phase"),
    ("evaluate", "checkpoint={ckpt} env.criteria.interlock=maybe", "env.criteria.interlock=maybe"),
    ("evaluate", "checkpoint={ckpt} env.criteria.mass_tolerance_g=0", "mass_tolerance_g=0.0: must be > 0"),
    # compare
    ("compare", "{ws}/missing", "argument multirun_dir: {ws}/missing: does not exist"),
    ("compare", "{ws}/a_file.txt", "is not a directory"),
    ("compare", "{ws}/empty", "no run with evaluation logs under"),
    ("compare", "{ws}/broken_sweep", "is not a readable pharmapick run"),
    ("compare", "{ws}/empty --out {ws}/a_file.txt", "argument --out: {ws}/a_file.txt: exists and is not a directory"),
    # benchmarks
    ("bench", "gpu", "invalid choice: 'gpu'"),
    ("bench", "env --robot ur5", "argument --robot: ur5: must be one of gantry, panda"),
    ("bench", "env --attempts 0", "argument --attempts: 0: must be >= 1"),
    ("bench", "env --width 8", "argument --width: 8: must be in [16, 2048]"),
    ("bench", "env --scene kitchen", "argument --scene: invalid choice: 'kitchen'"),
    ("bench", "env --segmentation fuzzy", "argument --segmentation: fuzzy: must be one of geometric, render"),
    ("bench", "perception --images abc", "argument --images: 'abc' is not an int"),
    ("bench", "perception --crop-size 300", "--crop-size 300: must fit the camera: <= 256"),
    ("bench", "perception --detector yolo", "argument --detector: yolo: must be one of oracle, depth, learned"),
    ("bench", "detector --images 0", "argument --images: 0: must be >= 1"),
    ("bench", "detector --scene single_drug", "argument --scene: invalid choice: 'single_drug'"),
    ("bench", "detector --weights nope.pt", "argument --weights: nope.pt: does not exist"),
    ("bench", "learner --batch-size 0", "argument --batch-size: 0: must be >= 1"),
    ("bench", "learner --workers 0", "argument --workers: 0: must be >= 1"),
    ("bench", "learner --attempts -1", "argument --attempts: -1: must be >= 0"),
    ("bench", "learner --algo ppo", "argument --algo: invalid choice: 'ppo'"),
    ("bench", "learner trainer.batch_size=0", "trainer.batch_size=0: must be >= 1"),
    ("bench", "learner --batch-size 999999", "trainer.batch_size=999999: must be <= buffer.capacity (20000)"),
    ("bench", "disk --attempts 0", "--attempts 0: must be >= 1"),
    ("bench", "disk --target -3", "--target -3: must be >= 1"),
    ("bench", "disk recording.mode=sometimes", "recording.mode=sometimes: must be one of"),
]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """A directory with a (never trained) checkpointed run, an empty directory, a plain file and a broken sweep."""
    ws = tmp_path_factory.mktemp("bad_inputs")
    cfg = TrainConfig(algo=algo_config("self_ddpg"))
    meta = {"run": run_identity(cfg), "config": json.loads(json.dumps(asdict(cfg), default=str))}
    progress = {"counters": asdict(Counters()), "logger_step": 0, "buffer_len": 0}
    save_checkpoint(ws / "run" / "checkpoints", 0, {"algo": "self_ddpg"}, progress, meta)
    (ws / "empty").mkdir()
    (ws / "a_file.txt").write_text("not a directory, not a log\n")
    broken = ws / "broken_sweep" / "0"
    (broken / "logs" / "csv" / "scalars" / "eval").mkdir(parents=True)
    (broken / "config.yaml").write_text("algo: [unclosed\n")
    (broken / "logs" / "csv" / "scalars" / "eval" / "success_rate.csv").write_text("16,0.5\n")
    return ws


def _tree(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*")}


def _fill(text: str, ws: Path) -> str:
    return text.replace("{ws}", str(ws)).replace("{ckpt}", str(ws / "run"))


def test_the_table_covers_every_command_line():
    assert len(BAD) >= 30 and {cli for cli, _, _ in BAD} == set(CLIS)


@pytest.mark.parametrize(("cli", "args", "says"), BAD, ids=[f"{c}: {a}" for c, a, _ in BAD])
def test_bad_input_is_a_short_error_that_writes_nothing(workspace, capfd, cli, args, says):
    argv = [_fill(a, workspace) for a in args.split()]
    if cli == "train":
        argv.append(f"hydra.run.dir={workspace / 'train_run'}")
    before = _tree(workspace)
    try:
        status = CLIS[cli](argv)
    except SystemExit as done:  # train.py's pre-check exits
        status = done.code
    out, err = capfd.readouterr()
    lines = (out + err).splitlines()
    assert status == 2, f"status {status}: {lines}"
    assert 1 <= len(lines) <= MAX_LINES and "Traceback" not in out + err, lines
    assert any(_fill(says, workspace) in line for line in lines), lines
    assert _tree(workspace) == before  # nothing written, nothing touched


# train.py with its pre-check switched off: what a launcher that composes on its own would run.
MAIN_ONLY = (
    "import runpy, sys; import pharmapick.training.command_line as cli; cli.validate_or_exit = lambda *a: None; "
    "sys.argv[0] = 'train.py'; runpy.run_path('train.py', run_name='__main__')"
)


def _process(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        pytest.param(
            ["train.py", "trainer.batch_size=0"], "error: trainer.batch_size=0: must be >= 1", marks=pytest.mark.slow
        ),
        # main's own check (a launcher may compose what the pre-check did not see): Hydra made the run directory
        # before main ran; main takes it back
        pytest.param(
            ["-c", MAIN_ONLY, "trainer.batch_size=0"],
            "error: trainer.batch_size=0: must be >= 1",
            marks=pytest.mark.slow,  # the same path in-process: tests/training/test_command_line.py
        ),
    ],
    ids=["batch_size", "main"],
)
def test_train_process_exits_2_and_makes_no_run_directory(tmp_path, args, says):
    run_dir = tmp_path / "run"
    proc = _process(*args, f"hydra.run.dir={run_dir}")
    lines = (proc.stdout + proc.stderr).splitlines()
    assert proc.returncode == 2 and lines == [says], lines
    assert not run_dir.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["-m", "pharmapick.evaluate", "checkpoint={ckpt}", "episodes=0"], "error: episodes=0: must be >= 1"),
        (["-m", "pharmapick.replay", "{ckpt}", "--window", "0"], "error: argument --window: 0: must be >= 1"),
        pytest.param(
            ["-m", "pharmapick.bench", "env", "--attempts", "0"],
            "error: argument --attempts: 0: must be >= 1",
            marks=pytest.mark.slow,
        ),
    ],
    ids=["evaluate", "replay", "bench"],
)
def test_module_process_exits_2_in_one_line(workspace, args, says):
    before = _tree(workspace)
    proc = _process(*[_fill(a, workspace) for a in args])
    lines = (proc.stdout + proc.stderr).splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith(says), lines
    assert _tree(workspace) == before
