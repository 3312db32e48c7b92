"""Every logger the README lists works after ``pip install -e .``: a tiny run per backend, its own files read back."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from train_helpers import ROOT, train_in_process

from pharmapick.training import run_outputs
from pharmapick.training.command_line import check_overrides
from pharmapick.training.config import LoggerConfig, TrainConfig

# A tiny run logs train/... after each 8-attempt batch and eval/... at 16 and 32 attempts.
TRAIN_STEPS, EVAL_STEPS = [8, 16, 24, 32], [16, 32]


def _run(tmp_path: Path, tiny: list[str], backend: str) -> Path:
    run_dir = tmp_path / backend
    train_in_process(run_dir, [f"logger={backend}", *tiny, "recording.mode=off"])
    return run_dir


def test_tensorboard_logger_writes_an_event_file(tmp_path, tiny):
    run_dir = _run(tmp_path, tiny, "tensorboard")
    (event_file,) = (run_dir / "logs").glob("events.out.tfevents.*")
    events = EventAccumulator(str(event_file))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"train/success_rate", "train/loss_value", "eval/success_rate", "time/run_attempts_per_s"} <= tags
    assert [e.step for e in events.Scalars("train/success_rate")] == TRAIN_STEPS
    assert [e.step for e in events.Scalars("eval/success_rate")] == EVAL_STEPS
    assert all(0.0 <= e.value <= 1.0 for e in events.Scalars("eval/success_rate"))


@pytest.mark.slow
def test_wandb_logger_writes_an_offline_run(tmp_path, tiny):
    run_dir = _run(tmp_path, tiny, "wandb")
    (offline_run,) = (run_dir / "wandb").glob("offline-run-*")  # offline: nothing was sent anywhere
    wandb_cli = Path(sys.executable).with_name("wandb")
    out = subprocess.run(
        [str(wandb_cli), "leet", "inspect", "--json", str(offline_run)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    history = [json.loads(line)["history"]["item"] for line in out.splitlines() if '"type":"history"' in line]
    success = [(h["train/step"], h["train/success_rate"]) for h in history if "train/success_rate" in h]
    assert [s for s, _ in success] == TRAIN_STEPS and all(0.0 <= v <= 1.0 for _, v in success)
    assert [h["eval/step"] for h in history if "eval/success_rate" in h] == EVAL_STEPS
    summary = subprocess.run(
        [str(wandb_cli), "leet", "inspect", "--summary", "--json", str(offline_run)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    run = json.loads(summary)
    assert run["project"] == "pharmapick" and run["state"] == "finished"  # train.py closes its logger


@pytest.mark.parametrize("backend", ["tensorboard", "wandb"])
def test_a_missing_logger_package_is_a_one_line_error(monkeypatch, backend):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == backend else real(name, *a))
    msg = check_overrides([f"logger={backend}"], ROOT / "conf")
    assert msg.startswith(f"logger={backend} needs the {backend} package, not installed: pip install '{backend}")
    assert "\n" not in msg
    assert check_overrides(["logger=csv"], ROOT / "conf") is None
    with pytest.raises(ImportError, match=f"^logger={backend} needs the {backend} package"):
        run_outputs.make_logger(TrainConfig(logger=LoggerConfig(backend=backend)), Path("/nonexistent"))


def test_the_install_hint_is_pharmapicks_own_pin(monkeypatch):
    monkeypatch.setattr(
        run_outputs.importlib.metadata, "requires", lambda name: ["tensorboard==2.21.0", "wandb==0.31.0"]
    )
    assert run_outputs._requirement("wandb") == "wandb==0.31.0"
    assert run_outputs._requirement("somethingelse") == "somethingelse"
