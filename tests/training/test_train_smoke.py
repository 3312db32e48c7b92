"""Entry-point smoke tests: a tiny real run per algorithm (in-process), MCAP contents; and the command line's
contract (``python train.py`` in a subprocess): a run, one-line errors and exit 2, --help, multirun."""

import csv
import json
import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest
from train_helpers import ROOT, run_cli, train_in_process, with_override

from pharmapick.recording import TOPIC_SCHEMAS, read_log
from pharmapick.training.checkpoint import load_checkpoint
from pharmapick.training.command_line import check_overrides

ALGO_OPTIONS = ", ".join(sorted(p.stem for p in (ROOT / "conf" / "algo").glob("*.yaml")))
"""conf/algo's options as the one-line errors and --help list them (the algorithms, their variants and ablations)."""
assert {"ddpg", "td3", "sac", "self_ddpg", "redq", "self_ddpg_paper"} <= set(ALGO_OPTIONS.split(", "))


def _scalar(run_dir: Path, name: str) -> list[tuple[int, float]]:
    path = next(run_dir.glob(f"logs/**/scalars/{name}.csv"))
    with open(path) as f:
        return [(int(r[0]), float(r[1])) for r in csv.reader(f)]


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac", "self_ddpg", "redq"])
def test_tiny_run_per_algorithm(request, tmp_path, tiny, algo):
    if algo == "self_ddpg":  # the default algorithm: the session's shared tiny run
        run_dir, args = request.getfixturevalue("tiny_run"), tiny
    else:
        run_dir, args = tmp_path / algo, [f"algo={algo}", *tiny]
        result = train_in_process(run_dir, args)
        assert result.attempts == 32 and result.updates == 4 and 0.0 <= result.best_success <= 1.0
        assert result.last_eval["eval/episodes"] == 2
    for name in ("config.yaml", "overrides.yaml", "provenance.json", "command.txt", "episodes.mcap"):
        assert (run_dir / name).is_file(), name
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["git_sha"] and "torch" in prov["versions"] and prov["overrides"] == args
    ck = run_dir / "checkpoints"
    steps = ["step-000000000016.torchrl", "step-000000000032.torchrl"]
    # one replay buffer (last's), no temporary or half-written entry left behind (hidden names included)
    assert sorted(p.name for p in ck.iterdir()) == ["best", "last", "replay-000000000032.torchrl", *steps]
    assert ck.joinpath("last").readlink().name == steps[1] and ck.joinpath("best").readlink().name in steps
    _, meta, _ = load_checkpoint(ck / "last")
    assert meta["step"] == 32 and meta["run"]["algo"] == algo
    # x-axis = grasp attempts
    assert [s for s, _ in _scalar(run_dir, "train/success_rate")] == [8, 16, 24, 32]
    assert [s for s, _ in _scalar(run_dir, "eval/success_rate")] == [16, 32]
    assert _scalar(run_dir, "train/loss_value")  # real updates happened
    # MCAP: Foxglove schemas and one /outcome per logged attempt (32 training + 2 x 2 evaluation)
    log = read_log(run_dir / "episodes.mcap")
    assert {t: s for t, s in log.topics.items()} == TOPIC_SCHEMAS
    assert log.message_counts["/outcome"] == 36
    assert sum(1 for e in log.episodes if e.phase == "train") == 32


@pytest.mark.parametrize(
    ("mode", "train_episodes", "eval_workers"),
    [("every_n", [0, 10, 20, 30], 0), pytest.param("eval_only", [], 1, marks=pytest.mark.slow)],
)
def test_every_evaluation_episode_is_recorded(tmp_path, tiny, mode, train_episodes, eval_workers):
    """The documented promise: every_n and eval_only thin out training episodes only; evaluation workers
    (tests/training/test_eval_workers.py: the same episodes) record every evaluation episode, in order, too."""
    run_dir = tmp_path / mode
    args = [
        *tiny,
        "trainer.eval_episodes=3",
        f"trainer.eval_workers={eval_workers}",
        f"recording.mode={mode}",
        "recording.every=10",
    ]
    train_in_process(run_dir, args)
    log = read_log(run_dir / "episodes.mcap")
    assert [e.episode for e in log.episodes if e.phase == "train"] == train_episodes
    evals = [(e.step, e.episode) for e in log.episodes if e.phase == "eval"]
    assert evals == [(s, i) for s in (16, 32) for i in range(3)]  # 2 evaluations x 3 episodes, in order


def test_bad_override_is_a_one_line_error(tmp_path):
    proc = run_cli(["algo=ppo", f"hydra.run.dir={tmp_path}"], check=False)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"error: algo=ppo: unknown option; valid: {ALGO_OPTIONS}"]
    msg = check_overrides(["trainer.total_attempts=many"], ROOT / "conf")  # the same check, in this process
    assert "could not be converted to Integer" in msg and "\n" not in msg


# train.py with its check before Hydra switched off: what a launcher that composes on its own runs.
NO_PRECHECK = (
    "import runpy, sys; import pharmapick.training.command_line as cli; cli.validate_or_exit = lambda *a: None; "
    "sys.argv[0] = 'train.py'; runpy.run_path('train.py', run_name='__main__')"
)


def test_a_command_line_run_and_an_error_inside_it(tmp_path, tiny):
    """``python train.py`` trains and records its command. Resuming that self_ddpg run directory as td3 is refused
    by the check before Hydra starts (so Hydra never rewrites the run's .hydra record); with that check switched
    off, as a launcher composes, the same error raised inside the Hydra job reaches the user as one line and exit
    2 too, and the checkpoint stays as it was."""
    run_dir = tmp_path / "run"
    half = with_override(tiny, "trainer.total_attempts=16")
    run_cli([f"hydra.run.dir={run_dir}", *half])
    prov = json.loads((run_dir / "provenance.json").read_text())
    assert prov["command"] == f"train.py hydra.run.dir={run_dir} {' '.join(half)}" and prov["overrides"] == half
    assert load_checkpoint(run_dir)[1]["step"] == 16
    before = (run_dir / "checkpoints" / "last").read_bytes()
    msg = check_overrides(["algo=td3", f"hydra.run.dir={run_dir}", *tiny], ROOT / "conf")  # train.py's first check
    assert msg.startswith("checkpoint was trained with algo='self_ddpg' but this run has algo='td3'")
    proc = subprocess.run(
        [sys.executable, "-c", NO_PRECHECK, "algo=td3", f"hydra.run.dir={run_dir}", *tiny],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"},
        timeout=600,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "trained with algo='self_ddpg'" in lines[0]
    assert "Traceback" not in proc.stdout + proc.stderr and not (run_dir / "error.txt").exists()
    assert (run_dir / "checkpoints" / "last").read_bytes() == before


@pytest.mark.slow
def test_a_failed_job_of_a_multirun_does_not_stop_the_others(tmp_path, tiny):
    """A sweep whose first job cannot run (it would resume a self_ddpg run as td3) reports that job in one line
    and still runs the next one; the sweep's exit status says a job failed."""
    sweep = tmp_path / "sweep"
    train_in_process(sweep / "same", with_override(tiny, "trainer.total_attempts=16"))
    args = ["-m", "algo=td3,self_ddpg", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=same", *tiny]
    proc = run_cli(args, check=False)
    assert proc.returncode != 0
    assert "error: checkpoint was trained with algo='self_ddpg' but this run has algo='td3'" in proc.stderr
    assert load_checkpoint(sweep / "same")[1]["step"] == 32  # the second job resumed the run and finished it


def test_a_mistyped_option_is_answered_before_the_heavy_imports():
    """train.py checks the override syntax and the group options before it imports the schema (the algorithms,
    torchrl, robosuite), so a typo is answered at once."""
    probe = (
        "import runpy, sys\n"
        "sys.argv = ['train.py', 'algo=ppo']\n"
        "try:\n    runpy.run_path('train.py', run_name='__main__')\n"
        "except SystemExit as e:\n"
        "    names = ('torchrl', 'robosuite', 'mujoco', 'pharmapick.training.config')\n"
        "    heavy = [m for m in names if m in sys.modules]\n"
        "    print(e.code, heavy)\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.stdout.strip().splitlines()[-1] == "2 []", proc.stdout + proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: algo=ppo: unknown option; valid: {ALGO_OPTIONS}"]


def test_algorithm_fields_are_typed_per_algorithm():
    """Each algorithm's config dataclass is its algo node: td3's fields exist for td3 only."""
    from pharmapick.training.command_line import check_overrides

    conf = Path(__file__).resolve().parents[2] / "conf"
    assert check_overrides(["algo=td3", "algo.policy_delay=3"], conf) is None
    assert check_overrides(["algo=sac", "algo.lr_alpha=0.001"], conf) is None
    msg = check_overrides(["algo=ddpg", "algo.policy_delay=3"], conf)
    assert "Key 'policy_delay' not in 'DDPGConfig'" in msg and "\n" not in msg
    msg = check_overrides(["algo=self_ddpg", "algo.actor_encoder_grad=maybe"], conf)
    assert "actor_encoder_grad" in msg


def test_help_lists_groups(capsys, monkeypatch):
    """``python train.py --help`` (train.py run as __main__ in this process: Hydra prints the help and exits 0)."""
    monkeypatch.setattr(sys, "argv", ["train.py", "--help"])
    with pytest.raises(SystemExit) as exit_:
        runpy.run_path(str(ROOT / "train.py"), run_name="__main__")
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    groups = {line.split(":")[0]: line.split(":", 1)[1].strip() for line in out.splitlines() if ": " in line}
    assert groups["algo"] == ALGO_OPTIONS
    for option in ("clutter", "identical_pair", "multi_drug", "single_drug"):
        assert option in groups["env"].split(", ")
    assert groups["robot"] == "gantry, panda"
    assert "adaptive_param" in groups["noise"] and "csv" in groups["logger"]
    assert groups["detector"] == "depth, learned, oracle"


# What a run learned from what it collected: a run that collects other data or updates differently logs other values.
LEARNED = ["train/success_rate", "train/loss_value", "train/loss_actor", "train/sigma", "eval/success_rate"]


@pytest.mark.slow
def test_two_worker_runs_are_reproducible_on_both_backends(tmp_path, tiny):
    """collector.workers=2 twice with MultiSyncCollector processes, once with Ray actors (a local Ray started and
    stopped by the run): the three runs log the same values, so the per-worker exploration streams are seeded from
    (seed, worker) alone and the (perturbed) actor weights reach the Ray actors as they reach the processes."""
    pytest.importorskip("ray")
    runs = {}
    for name, backend in [("mp", "mp"), ("mp_again", "mp"), ("ray", "ray")]:
        run_dir = tmp_path / name
        # after tiny, whose one-worker default this test overrides
        train_in_process(run_dir, [*tiny, f"collector.backend={backend}", "collector.workers=2"])
        assert load_checkpoint(run_dir)[1]["step"] == 32
        runs[name] = {k: _scalar(run_dir, k) for k in LEARNED}
    assert [s for s, _ in runs["mp"]["train/success_rate"]] == [8, 16, 24, 32]
    assert len(runs["mp"]["train/loss_value"]) == 4  # an update after every batch (the buffer holds a batch)
    assert runs["mp_again"] == runs["mp"]
    assert runs["ray"] == runs["mp"]
