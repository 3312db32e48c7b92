"""Checkpoints and resume: 2N steps == N steps + resume for N more; bad checkpoints are clear errors."""

import csv
from pathlib import Path

import pytest
import torch
from train_helpers import run_train

from pharmapick.recording import read_log
from pharmapick.training.checkpoint import load_checkpoint


def _rows(run_dir: Path, name: str) -> list[list[str]]:
    rows = []
    for path in sorted(run_dir.glob(f"logs/**/scalars/{name}.csv")):
        with open(path) as f:
            rows += list(csv.reader(f))
    return rows


def _flat_state(path: Path) -> dict:
    state, _, _ = load_checkpoint(path)
    return {k: v for k, v in state["agent"]["loss"].items() if torch.is_tensor(v)}, state["counters"]


def test_resume_is_equivalent_to_an_uninterrupted_run(tmp_path, tiny):
    full, part = tmp_path / "full", tmp_path / "part"
    run_train([f"hydra.run.dir={full}", *tiny])  # 32 attempts straight
    half = [a if not a.startswith("trainer.total_attempts") else "trainer.total_attempts=16" for a in tiny]
    run_train([f"hydra.run.dir={part}", *half])  # 16 attempts, then stop
    run_train([f"hydra.run.dir={part}", *tiny])  # same run directory: resumes from checkpoints/last
    params_a, counters_a = _flat_state(full / "checkpoints" / "last")
    params_b, counters_b = _flat_state(part / "checkpoints" / "last")
    assert counters_a == counters_b and counters_a["attempts"] == 32
    assert params_a.keys() == params_b.keys()
    for k in params_a:
        assert torch.equal(params_a[k], params_b[k]), k
    for metric in ("train/success_rate", "train/loss_value", "eval/success_rate", "train/sigma"):
        assert _rows(full, metric) == _rows(part, metric), metric
    assert (part / "episodes.mcap").is_file() and (part / "episodes-0001.mcap").is_file()


def test_missing_and_corrupt_checkpoints_are_clear_errors(tmp_path, tiny):
    proc = run_train([f"hydra.run.dir={tmp_path / 'a'}", f"resume={tmp_path / 'nowhere'}", *tiny], check=False)
    assert proc.returncode != 0 and "does not exist" in proc.stderr
    run = tmp_path / "b"
    half = [a if not a.startswith("trainer.total_attempts") else "trainer.total_attempts=16" for a in tiny]
    run_train([f"hydra.run.dir={run}", *half])
    last = run / "checkpoints" / "last"  # a symlink to the step-000000000016.torchrl archive
    last.write_bytes(last.read_bytes()[:1000])  # truncated file
    proc = run_train([f"hydra.run.dir={run}", *tiny], check=False)
    assert proc.returncode != 0 and "corrupt or truncated" in proc.stderr


def test_resume_into_a_different_config_is_refused(tmp_path, tiny):
    run = tmp_path / "c"
    half = [a if not a.startswith("trainer.total_attempts") else "trainer.total_attempts=16" for a in tiny]
    run_train([f"hydra.run.dir={run}", *half])
    _, meta, _ = load_checkpoint(run / "checkpoints" / "last")
    assert meta["run"]["algo"] == "self_ddpg"
    proc = run_train([f"hydra.run.dir={tmp_path / 'd'}", f"resume={run}", "algo=ddpg", *tiny], check=False)
    assert proc.returncode != 0 and "trained with algo='self_ddpg'" in proc.stderr


def _tb_scalars(run_dir: Path, name: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events_dir,) = {p.parent for p in run_dir.rglob("events.out.tfevents.*")}  # one directory, one file per run
    acc = EventAccumulator(str(events_dir), size_guidance={"scalars": 0}).Reload()  # reads them in order, purging
    return [(e.step, e.value) for e in acc.Scalars(name)]


@pytest.mark.parametrize("backend", ["csv", "tensorboard"])
def test_resuming_an_older_checkpoint_logs_each_step_once(tmp_path, tiny, backend):
    """A run that goes past its checkpoint and is resumed from it (what a kill does) logs each step once."""
    straight, redone = tmp_path / "straight", tmp_path / "redone"
    logger = [f"logger={backend}"]
    run_train([f"hydra.run.dir={straight}", *tiny, *logger])
    run_train([f"hydra.run.dir={redone}", *tiny, *logger])  # 32 attempts: metrics up to 32 are on disk
    older = sorted((redone / "checkpoints").glob("step-*016.torchrl"))[0]
    run_train([f"hydra.run.dir={redone}", f"resume={older}", *tiny, *logger])  # attempts 17..32 again
    for metric in ("train/success_rate", "train/loss_value", "eval/success_rate"):
        if backend == "csv":
            a, b = _rows(straight, metric), _rows(redone, metric)
        else:
            a, b = _tb_scalars(straight, metric), _tb_scalars(redone, metric)
        steps = [int(float(r[0])) for r in b]
        assert steps == sorted(set(steps)) == [int(float(r[0])) for r in a], metric  # each step once
        # Up to the checkpoint the series is the straight run's; after it, the resumed run's (an older checkpoint
        # has no replay buffer, so the redone updates differ: kill -9 resumes from last, which has it).
        assert [r for r in b if float(r[0]) <= 16] == [r for r in a if float(r[0]) <= 16], metric
    log = read_log(redone)
    assert sorted(e.episode for e in log.episodes if e.phase == "train") == list(range(32))
    assert sorted(m["step"] for m in log.metrics) == [16, 32]
