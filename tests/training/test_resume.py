"""Checkpoints and resume: 2N steps == N steps + resume for N more; bad checkpoints are clear errors."""

import csv
from pathlib import Path

import pytest
import torch
from train_helpers import train_in_process, with_override

from pharmapick.recording import read_log
from pharmapick.training.checkpoint import CheckpointError, load_checkpoint


def _rows(run_dir: Path, name: str) -> list[list[str]]:
    rows = []
    for path in sorted(run_dir.glob(f"logs/**/scalars/{name}.csv")):
        with open(path) as f:
            rows += list(csv.reader(f))
    return rows


def _flat_state(path: Path) -> dict:
    state, _, _ = load_checkpoint(path)
    return {k: v for k, v in state["agent"]["loss"].items() if torch.is_tensor(v)}, state["counters"]


def _straight_and_resumed(tmp_path: Path, overrides: list[str]) -> tuple[Path, Path]:
    """The run trained straight (``full``) and the same run stopped after 16 attempts and resumed (``part``)."""
    full, part = tmp_path / "full", tmp_path / "part"
    train_in_process(full, overrides)
    train_in_process(part, with_override(overrides, "trainer.total_attempts=16"))
    train_in_process(part, overrides)
    return full, part


def _same_weights(full: Path, part: Path) -> tuple[dict, dict]:
    """Assert both runs' last checkpoints hold the same weights; their counters."""
    params_a, counters_a = _flat_state(full / "checkpoints" / "last")
    params_b, counters_b = _flat_state(part / "checkpoints" / "last")
    assert params_a.keys() == params_b.keys()
    for k in params_a:
        assert torch.equal(params_a[k], params_b[k]), k
    return counters_a, counters_b


def test_resume_is_equivalent_to_an_uninterrupted_run(tmp_path, tiny, tiny_run):
    full, part = tiny_run, tmp_path / "part"  # the session's 32 attempts straight
    train_in_process(part, with_override(tiny, "trainer.total_attempts=16"))  # 16 attempts, then stop
    train_in_process(part, tiny)  # same run directory: resumes from checkpoints/last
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
    with pytest.raises(ValueError, match="nowhere: does not exist"):  # the config's check
        train_in_process(tmp_path / "a", [f"resume={tmp_path / 'nowhere'}", *tiny])
    assert not (tmp_path / "a").exists()  # refused before anything was written
    run = tmp_path / "b"
    train_in_process(run, with_override(tiny, "trainer.total_attempts=16"))
    last = run / "checkpoints" / "last"  # a symlink to the step-000000000016.torchrl archive
    last.write_bytes(last.read_bytes()[:1000])  # truncated file
    config = (run / "config.yaml").read_text()
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        train_in_process(run, tiny)
    assert (run / "config.yaml").read_text() == config


def test_resume_into_a_different_config_is_refused(tmp_path, tiny, tiny_run):
    run = tiny_run
    _, meta, _ = load_checkpoint(run / "checkpoints" / "last")
    assert meta["run"]["algo"] == "self_ddpg"
    with pytest.raises(CheckpointError, match="trained with algo='self_ddpg'"):
        train_in_process(tmp_path / "d", [f"resume={run}", "algo=ddpg", *tiny])
    assert not (tmp_path / "d").exists()


def _tb_scalars(run_dir: Path, name: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events_dir,) = {p.parent for p in run_dir.rglob("events.out.tfevents.*")}  # one directory, one file per run
    acc = EventAccumulator(str(events_dir), size_guidance={"scalars": 0}).Reload()  # reads them in order, purging
    return [(e.step, e.value) for e in acc.Scalars(name)]


@pytest.mark.parametrize("backend", ["csv", pytest.param("tensorboard", marks=pytest.mark.slow)])
def test_resuming_an_older_checkpoint_logs_each_step_once(tmp_path, tiny, tiny_run, backend):
    """A run that goes past its checkpoint and is resumed from it (what a kill does) logs each step once."""
    straight, redone = tmp_path / "straight", tmp_path / "redone"
    logger = [f"logger={backend}"]
    if backend == "csv":
        straight = tiny_run  # the session's run: csv is the default logger
    else:
        train_in_process(straight, [*tiny, *logger])
    train_in_process(redone, [*tiny, *logger])  # 32 attempts: metrics up to 32 are on disk
    older = sorted((redone / "checkpoints").glob("step-*016.torchrl"))[0]
    train_in_process(redone, [f"resume={older}", *tiny, *logger])  # attempts 17..32 again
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


@pytest.mark.slow
def test_a_tote_picked_down_across_a_resume_goes_on_exactly(tmp_path, tiny):
    """A work order crosses the checkpoint (5 requests per tote, checkpoint at 16 attempts): the resumed run's
    collection goes on from the tote its checkpoint left (the packs gone, the rest where they lay), so its series,
    weights and dispensed serials are the uninterrupted run's."""
    tote = [*tiny, "catalogue=generated", "env=tote", "detector=oracle", "env.scene.n_boxes=12"]
    # 5: an order is open at the checkpoint and at the run's end (7 ended at 32 with the tote's bellows cup)
    tote += ["env.scene.order_size=5", "trainer.eval_episodes=8"]
    full, part = _straight_and_resumed(tmp_path, tote)
    counters_a, counters_b = _same_weights(full, part)
    assert counters_a == counters_b and counters_a["attempts"] == 32
    assert counters_a["order_states"][0][2] == 1.0  # the order goes on past the run's end
    for metric in ("train/success_rate", "eval/success_rate", "train/sigma"):
        assert _rows(full, metric) == _rows(part, metric), metric
    episodes = [read_log(run) for run in (full, part)]
    train = [
        [(e.episode, e.outcome["request"], e.outcome["reason"]) for e in log.episodes if e.phase == "train"]
        for log in episodes
    ]
    assert train[0] == train[1]
    assert max(r for _, r, _ in train[0]) == 4  # requests 0..4 of one tote: the tote persisted


@pytest.mark.slow
def test_two_workers_pick_their_totes_down_across_a_resume_exactly(tmp_path, tiny):
    """Each of two collection worker processes goes on with its own tote after a resume (its scene is the last
    attempt of its rows of the worker-major batch): the same series and weights as the run without a stop."""
    tote = [*tiny, "catalogue=generated", "env=tote", "detector=oracle", "env.scene.n_boxes=10"]
    tote += ["env.scene.order_size=5", "collector.workers=2", "trainer.eval_episodes=2"]
    full, part = _straight_and_resumed(tmp_path, tote)
    counters_a, counters_b = _same_weights(full, part)
    assert counters_a == counters_b and len(counters_a["order_states"]) == 2
    for metric in ("train/success_rate", "train/sigma"):
        assert _rows(full, metric) == _rows(part, metric), metric
