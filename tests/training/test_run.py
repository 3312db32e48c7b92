"""The run's bookkeeping (:mod:`pharmapick.training.run`): what it writes as its config is the typed config, and a
failing run still closes every part it opened, in :data:`~pharmapick.training.run.SHUTDOWN_ORDER`."""

import multiprocessing
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from train_helpers import ROOT, train_in_process, with_override

from pharmapick.recording import read_log
from pharmapick.training import loop
from pharmapick.training.collection import CollectedBatches
from pharmapick.training.config import compose_dictconfig
from pharmapick.training.run import SHUTDOWN_ORDER, Run
from pharmapick.training.run_outputs import config_yaml

CONF = ROOT / "conf"
GROUPS = {
    group.name: [str(path.relative_to(group).with_suffix("")) for path in sorted(group.rglob("*.yaml"))]
    for group in sorted(p for p in CONF.iterdir() if p.is_dir() and p.name != "hydra")
}
ROWS = [
    [f"{g}={options[i % len(options)]}" for g, options in GROUPS.items()] for i in range(max(map(len, GROUPS.values())))
]
"""Every option of every group, in as few compositions as the largest group has options."""


def test_the_written_config_is_the_composed_one_for_every_option():
    """config.yaml comes from the typed config alone: for every option of every group, the text the composed
    DictConfig (what train.py's Hydra job holds) would write."""
    assert {"algo", "env", "experiment", "detector", "noise"} <= set(GROUPS)
    for overrides in [[], *ROWS, ["collector.workers=3", "seed=7"]]:
        dcfg = compose_dictconfig(overrides, CONF)
        assert config_yaml(OmegaConf.to_object(dcfg)) == OmegaConf.to_yaml(dcfg, resolve=True), overrides


def test_a_failing_run_closes_every_part_in_order(tmp_path: Path, tiny, monkeypatch):
    """An evaluation that raises, and a collection whose close raises too: every other part is still closed, in
    SHUTDOWN_ORDER, and the errors chain (the close's error, raised while the evaluation's was handled)."""
    closed = []
    hold = Run._hold

    def noted(self, name, close):
        def close_and_note():
            close()
            closed.append(name)

        hold(self, name, close_and_note)

    def evaluation_fails(*args, **kwargs):
        raise RuntimeError("the evaluation failed")

    close_collection = CollectedBatches.close

    def collection_close_fails(self):
        close_collection(self)
        raise OSError("the collection's close failed")

    monkeypatch.setattr(Run, "_hold", noted)
    monkeypatch.setattr(loop, "evaluate", evaluation_fails)
    monkeypatch.setattr(CollectedBatches, "close", collection_close_fails)
    run_dir = tmp_path / "run"
    with pytest.raises(OSError, match="the collection's close failed") as err:
        train_in_process(run_dir, [*with_override(tiny, "trainer.total_attempts=16"), "trainer.eval_workers=1"])
    assert isinstance(err.value.__context__, RuntimeError) and "evaluation failed" in str(err.value.__context__)
    assert closed == [name for name in SHUTDOWN_ORDER if name != "collection"]
    assert not multiprocessing.active_children()  # the evaluation worker stopped
    log = read_log(run_dir / "episodes.mcap")  # closed: the episode log reads to its end
    assert [e.episode for e in log.episodes if e.phase == "train"] == list(range(16))


def test_a_run_that_cannot_learn_says_why():
    """Shorter than the warm-up, or than one replay batch: a warning names the settings; a normal run says nothing."""
    from pharmapick.training.config import TrainConfig
    from pharmapick.training.setup_checks import learning_problem

    cfg = TrainConfig()
    assert learning_problem(cfg) is None
    cfg.trainer.total_attempts = 64
    assert "trainer.total_attempts=64 <= trainer.warmup_attempts=160" in learning_problem(cfg)
    cfg.trainer.warmup_attempts, cfg.trainer.batch_size = 0, 128
    assert "trainer.batch_size=128" in learning_problem(cfg)


def test_torchrl_lines_are_plain_where_the_console_is_not_a_terminal():
    import io
    import logging

    import torchrl  # noqa: F401 (its console handler)

    from pharmapick.training.run_outputs import plain_library_logs

    handler = logging.getLogger("torchrl").handlers[0]
    before = handler.formatter
    try:
        plain_library_logs(io.StringIO())
        record = logging.LogRecord("torchrl", logging.INFO, __file__, 1, "collector started", None, None)
        line = handler.format(record)
        assert "collector started" in line and "\033[" not in line
        assert plain_library_logs(io.StringIO()) is False  # already plain
    finally:
        handler.setFormatter(before)
