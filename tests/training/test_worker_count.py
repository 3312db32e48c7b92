"""``collector.workers=auto`` (the default): one worker per core the process may use, resolved once and written into
the run's config.yaml; a number stays that number; anything else is a one-line error. ``env.segmentation=auto``:
the oracle detector gets the geometric segmentation, the others none."""

import os

import pytest
from train_helpers import TINY, train_in_process, with_override

from pharmapick.training import config
from pharmapick.training.config import CollectorConfig, compose_config, segmentation_mode, worker_count
from pharmapick.validation import validate


def test_auto_is_one_worker_per_usable_core_up_to_8_that_divide_the_batch(monkeypatch):
    assert 1 <= config.usable_cores() <= len(os.sched_getaffinity(0))

    def count(cores: int, batch: int = 16, workers="auto") -> int:
        monkeypatch.setattr(config, "usable_cores", lambda: cores)
        return worker_count(compose_config([f"trainer.attempts_per_batch={batch}", f"collector.workers={workers}"]))

    assert CollectorConfig().workers == "auto"
    assert [count(c) for c in (1, 2, 3, 4, 12, 64)] == [1, 2, 2, 4, 8, 8]  # 16 attempts per batch
    assert count(12, batch=24) == 8 and count(5, batch=24) == 4 and count(2, batch=7) == 1
    assert count(64, workers=3) == 3  # a number stays that number


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (0, "collector.workers=0: must be >= 1"),
        (1.5, "collector.workers=1.5: must be a whole number"),
        ("many", "collector.workers=many: must be a number >= 1 or auto"),
        (None, "collector.workers=null: must be a number >= 1 or auto"),
        ([2], "collector.workers=[2]: must be a number >= 1 or auto"),
        (True, "collector.workers=true: must be a number >= 1 or auto"),
    ],
)
def test_a_bad_worker_count_is_one_line(value, message):
    problems = [str(v) for v in validate(CollectorConfig(workers=value), "collector")]
    assert problems == [message]


def test_the_composed_default_is_auto_and_the_paper_protocol_keeps_one_worker():
    assert compose_config([]).collector.workers == "auto"
    assert compose_config(["experiment=paper"]).collector.workers == 1
    assert compose_config(["collector.workers=2"]).collector.workers == 2


def test_auto_segmentation_follows_the_detector():
    assert segmentation_mode(compose_config(["detector=oracle"])) == "geometric"
    assert segmentation_mode(compose_config(["detector=learned"])) == "none"
    assert segmentation_mode(compose_config(["detector=learned", "env.segmentation=render"])) == "render"


def test_a_run_writes_the_resolved_count_into_its_config(tmp_path, monkeypatch):
    """auto on a one-core machine: one in-process worker, and config.yaml says 1, not auto."""
    monkeypatch.setattr(config, "usable_cores", lambda: 1)
    short = ["trainer.total_attempts=8", "trainer.eval_every=0", "trainer.checkpoint_every=0", "recording.mode=off"]
    args = with_override(TINY, "collector.workers=auto")
    for override in short:
        args = with_override(args, override)
    result = train_in_process(tmp_path / "run", args)
    assert result.attempts == 8
    assert "  workers: 1\n" in (tmp_path / "run" / "config.yaml").read_text()


def test_a_resumed_auto_run_keeps_the_count_its_checkpoint_was_collected_with(tmp_path, monkeypatch):
    """Trained with auto on one core, resumed with auto where two would be chosen: it stays at one worker."""
    monkeypatch.setattr(config, "usable_cores", lambda: 1)
    run_dir = tmp_path / "run"
    short = ["trainer.eval_every=0", "trainer.checkpoint_every=8", "recording.mode=off"]
    args = with_override(TINY, "collector.workers=auto")
    for override in [*short, "trainer.total_attempts=8"]:
        args = with_override(args, override)
    train_in_process(run_dir, args)
    monkeypatch.setattr(config, "usable_cores", lambda: 2)
    result = train_in_process(run_dir, with_override(args, "trainer.total_attempts=16"))
    assert result.attempts == 16
    assert "  workers: 1\n" in (run_dir / "config.yaml").read_text()
