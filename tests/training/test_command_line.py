"""train.py's job wrapper: any error raised inside the run is one line on stderr and exit 2."""

import pytest

from pharmapick.training.checkpoint import CheckpointError
from pharmapick.training.command_line import one_line_errors
from pharmapick.validation import ConfigError

HYDRA_FILES = (".hydra", "train.log")


def _hydra_run_dir(tmp_path):
    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (run_dir / "train.log").write_text("")
    return run_dir


def _run(run_dir, error, capsys):
    with pytest.raises(SystemExit) as exit_, one_line_errors(run_dir, HYDRA_FILES):
        raise error
    return exit_.value.code, capsys.readouterr().err.splitlines()


@pytest.mark.parametrize(
    "error",
    [ConfigError("trainer.batch_size=0: must be >= 1"), CheckpointError("checkpoint was trained with algo='td3'")],
)
def test_a_setup_error_is_one_line_and_takes_back_hydras_files(tmp_path, capsys, monkeypatch, error):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    run_dir = _hydra_run_dir(tmp_path)
    code, err = _run(run_dir, error, capsys)
    assert code == 2 and err == [f"error: {error}"]
    assert not run_dir.exists()  # nothing but Hydra's own files was there


def test_a_setup_error_keeps_a_run_directory_that_holds_a_run(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    run_dir = _hydra_run_dir(tmp_path)
    (run_dir / "checkpoints").mkdir()
    code, err = _run(run_dir, CheckpointError("checkpoint x is corrupt or truncated (EOFError)"), capsys)
    assert code == 2 and err == ["error: checkpoint x is corrupt or truncated (EOFError)"]
    assert sorted(p.name for p in run_dir.iterdir()) == [".hydra", "checkpoints", "train.log"]


def test_any_other_error_is_one_line_with_its_traceback_in_the_run_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    run_dir = _hydra_run_dir(tmp_path)
    code, err = _run(run_dir, KeyError("observation"), capsys)
    path = run_dir / "error.txt"
    assert code == 2 and err == [f"error: KeyError: 'observation' (traceback: {path})"]
    text = path.read_text()
    assert text.startswith("Traceback (most recent call last):") and text.rstrip().endswith("KeyError: 'observation'")


def test_hydra_full_error_lets_the_error_through(tmp_path, monkeypatch):
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(KeyError), one_line_errors(tmp_path, HYDRA_FILES):
        raise KeyError("observation")
