"""``python -m pharmapick.replay``: numbers agree with what was recorded; plots, frames and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pharmapick.analysis.plots import plot_learning_curve
from pharmapick.analysis.replay import main
from pharmapick.analysis.summary import learning_curves, rolling_success
from pharmapick.recording import EpisodeRecorder, read_log
from pharmapick.recording.synthetic import synthetic_episode

N = 40


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    """A run directory with one log of N synthetic episodes; returns it and the outcomes written."""
    directory = tmp_path_factory.mktemp("run")
    rng = np.random.default_rng(3)
    outcomes = []
    with EpisodeRecorder(directory / "episodes.mcap", metadata={"seed": 11}, max_episodes_per_chunk=4) as rec:
        for i in range(N):
            ep = synthetic_episode(i, rng, size=64, n_candidates=8)
            rec.record_episode(**ep)
            outcomes.append(ep["outcome"] | {"phase": ep["phase"]})
    return directory, outcomes


def _replay_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main([*argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # one JSON object on one line
    return json.loads(out)


def test_json_numbers_agree_with_what_was_written(run_dir, capsys) -> None:
    directory, outcomes = run_dir
    summary = _replay_json(capsys, str(directory / "episodes.mcap"))
    assert summary["episodes"] == N
    assert summary["success_rate"] == pytest.approx(np.mean([o["success"] for o in outcomes]))
    assert summary["mispicks"] == sum(o["mispick"] for o in outcomes)
    for drug in {o["drug"] for o in outcomes}:
        mine = [o for o in outcomes if o["drug"] == drug]
        assert summary["by_drug"][drug]["episodes"] == len(mine)
        assert summary["by_drug"][drug]["success_rate"] == pytest.approx(np.mean([o["success"] for o in mine]))
    assert sum(row["episodes"] for row in summary["by_scene"].values()) == N
    assert summary["phases"] == {"eval": 4, "train": 36}
    failures = [o["reason"] for o in outcomes if not o["success"]]
    assert summary["reasons"] == {r: failures.count(r) for r in set(failures)}
    assert summary["force"]["mean"] == pytest.approx(np.mean([o["force"] for o in outcomes]))
    assert summary["lift_height"]["max"] == pytest.approx(0.05)
    assert summary["seed"] == 11 and summary["truncated_files"] == []
    # a run directory gives the same numbers as its file
    assert _replay_json(capsys, str(directory))["success_rate"] == summary["success_rate"]


def test_replay_of_a_truncated_copy_returns_every_complete_episode(run_dir, tmp_path, capsys) -> None:
    directory, _ = run_dir
    data = (directory / "episodes.mcap").read_bytes()
    cut = tmp_path / "episodes.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    summary = _replay_json(capsys, str(cut))
    complete = len(read_log(cut).episodes)
    assert summary["episodes"] == complete and 16 <= complete < N
    assert summary["truncated_files"] == [str(cut)]


def test_plot_and_frames_write_png(run_dir, tmp_path, capsys) -> None:
    directory, _ = run_dir
    plot, frames = tmp_path / "curve.png", tmp_path / "frames"
    args = [str(directory), "--plot", str(plot), "--frames", str(frames), "--max-frames", "5"]
    assert main(args) == 0
    assert "learning curve" in capsys.readouterr().out
    image = cv2.imread(str(plot))
    assert image is not None and image.shape[0] > 100 and image.std() > 10
    pngs = sorted(frames.glob("*.png"))
    assert len(pngs) == 5 and pngs[0].name == "0000_ep000000_train.png" and pngs[-1].name.endswith("ep000039_eval.png")
    frame = cv2.imread(str(pngs[0]))
    assert frame.shape == (512, 512, 3)
    # the detection outlines are drawn in green (BGR ~ (51, 229, 25)) on the grey synthetic image
    green = (frame[..., 1] > 200) & (frame[..., 0] < 90) & (frame[..., 2] < 90)
    assert green.sum() > 100


def test_learning_curve_png_size_and_colours(run_dir, tmp_path) -> None:
    directory, _ = run_dir
    path = plot_learning_curve(read_log(directory).episodes, tmp_path / "sub" / "curve.png", window=10)
    image = cv2.imread(str(path))
    assert path == tmp_path / "sub" / "curve.png" and image.shape == (540, 960, 3)  # 9.6 x 5.4 in at 100 dpi
    # the training line in matplotlib's first colour (#1f77b4), the 4 evaluation points (and the legend's) in its second
    blue = np.all(np.abs(image.astype(int) - (180, 119, 31)) < 30, axis=-1).sum()
    orange = np.all(np.abs(image.astype(int) - (14, 127, 255)) < 30, axis=-1).sum()
    assert blue > 500 and 4 * 20 < orange < 4 * 200


def test_rolling_success_numbers() -> None:
    np.testing.assert_allclose(rolling_success([1, 0, 1, 1], window=2), [1.0, 0.5, 0.5, 1.0])
    assert rolling_success([], window=5).size == 0


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"not an mcap file at all", "is not an MCAP file (bad magic)"), (b"\x89MCAP0\r\n\x01", "truncated")],
)
def test_bad_files_are_one_line_errors_with_status_2(tmp_path, capsys, content: bytes, message: str) -> None:
    path = tmp_path / "episodes.mcap"
    path.write_bytes(content)
    assert main([str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and message in captured.err and captured.err.count("\n") == 1
    assert main([str(tmp_path / "missing.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_module_entry_point(run_dir, tmp_path) -> None:
    directory, _ = run_dir
    ok = subprocess.run([sys.executable, "-m", "pharmapick.replay", str(directory), "--json"], capture_output=True)
    assert ok.returncode == 0 and json.loads(ok.stdout)["episodes"] == N
    (tmp_path / "bad.mcap").write_text("hello")
    bad = subprocess.run([sys.executable, "-m", "pharmapick.replay", str(tmp_path / "bad.mcap")], capture_output=True)
    assert bad.returncode == 2 and b"Traceback" not in bad.stderr and bad.stderr.count(b"\n") == 1


def test_where_keeps_only_the_episodes_asked_for(run_dir, tmp_path, capsys) -> None:
    directory, outcomes = run_dir
    chased = [i for i, o in enumerate(outcomes) if o["reason"] == "wrong_drug"]
    assert chased  # the synthetic log has some
    summary = _replay_json(capsys, str(directory), "--where", "reason=wrong_drug")
    assert summary["episodes"] == len(chased) and summary["where"] == "reason=wrong_drug"
    assert summary["mispicks"] == len(chased) and summary["dispensed_mispicks"] == len(chased)
    frames = tmp_path / "frames"
    assert main([str(directory), "--frames", str(frames), "--where", "reason=wrong_drug", "--max-frames", "50"]) == 0
    assert sorted(int(p.name[7:13]) for p in frames.glob("*.png")) == chased
    assert capsys.readouterr().out.startswith(f"where reason=wrong_drug: {len(chased)} episodes\n")
    both = _replay_json(capsys, str(directory), "--where", "drug=aspirin", "--where", "phase=eval,train")
    assert both["episodes"] == sum(o["drug"] == "aspirin" for o in outcomes) > 0


def test_where_that_matches_nothing_says_so_in_one_line(run_dir, capsys) -> None:
    directory, _ = run_dir
    assert main([str(directory), "--where", "reason=mispick_caught"]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert captured.err.startswith(f"no episode matches --where reason=mispick_caught ({N} episodes read; reason")
    assert "wrong_drug" in captured.err  # the values that are there


def test_where_bad_syntax_is_a_one_line_error(run_dir, capsys) -> None:
    directory, _ = run_dir
    for bad in ("reason", "=wrong_drug", "colour=red"):
        assert main([str(directory), "--where", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: argument --where:")


def test_where_compares_randomization_draws_and_measurements(run_dir, capsys) -> None:
    directory, _ = run_dir
    log = read_log(directory, images=False)
    assert {round(ep.randomization["light_scale"], 6) for ep in log.episodes} == {0.5 + k / 10 for k in range(10)}
    dim = _replay_json(capsys, str(directory), "--where", "light_scale<0.7")
    bright = _replay_json(capsys, str(directory), "--where", "light_scale>=0.7")
    assert dim["episodes"] == N // 5 and dim["episodes"] + bright["episodes"] == N and dim["where"] == "light_scale<0.7"
    both = _replay_json(capsys, str(directory), "--where", "light_scale<=0.6", "--where", "lift_height>0.01")
    assert both["episodes"] == sum(
        ep.randomization["light_scale"] <= 0.6 and ep.outcome["lift_height"] > 0.01 for ep in log.episodes
    )
    assert main([str(directory), "--where", "light_scale<0.1"]) == 1
    assert "light_scale values here: 0.5 to 1.4" in capsys.readouterr().err
    for bad in ("light_scale<dark", "light_scale=~1", "reason<3", "glare>1"):
        assert main([str(directory), "--where", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: argument --where:")


def test_the_text_curve_is_the_plots_training_curve_and_evaluations_stand_apart(run_dir, capsys) -> None:
    """The summary's rolling success is over training episodes only, as the plot draws it; each evaluation step's
    success is its own series (mixing them made the text disagree with the curve)."""
    directory, outcomes = run_dir
    out = _replay_json(capsys, str(directory))
    log = read_log(directory / "episodes.mcap")
    x, y, ex, ey = learning_curves(log.episodes, window=50)
    assert out["rolling_success"]["step"] == x.astype(int).tolist()
    np.testing.assert_allclose(out["rolling_success"]["success_rate"], np.round(y, 4))
    train = [o["success"] for o in outcomes if o["phase"] == "train"]
    assert out["rolling_success"]["success_rate"][-1] == pytest.approx(np.mean(train[-50:]), abs=1e-4)
    evals = [(i + 1, o["success"]) for i, o in enumerate(outcomes) if o["phase"] == "eval"]
    assert out["evaluations"] == {"step": [s for s, _ in evals], "success_rate": [float(ok) for _, ok in evals]}
    assert ex.astype(int).tolist() == out["evaluations"]["step"] and ey.tolist() == out["evaluations"]["success_rate"]
    assert main([str(directory)]) == 0
    text = capsys.readouterr().out
    assert "rolling training success" in text and "evaluations (success by grasp attempt): 10:" in text
