"""The robustness table and the calibration command, run in-process on the session's tiny run."""

import json

import pytest

from pharmapick.analysis.robustness import ROWS, main, row_overrides
from pharmapick.calibrate import main as calibrate
from pharmapick.sim.calibration import Calibration
from pharmapick.training.config import compose_config
from pharmapick.validation import validate


def test_every_row_is_a_valid_evaluation_config():
    assert row_overrides("shifted") == ["randomization=shifted"]
    assert row_overrides("clean") == ["randomization=none"]
    for row in ROWS:
        assert validate(compose_config(row_overrides(row))) == [], row
    darker = compose_config(row_overrides("darker")).env.randomization
    assert tuple(darker.light_scale) == (0.55, 0.55) and tuple(darker.exposure) == (1.0, 1.0) and darker.name == "none"


def test_a_table_of_two_rows_and_a_resumed_third(tiny_run, tmp_path, capsys):
    out = tmp_path / "table"
    args = ["--run", f"tiny={tiny_run}", "--episodes", "2", "--no-mcap", "--out", str(out)]
    assert main([*args, "--rows", "clean", "pose_1cm_wrong"]) == 0
    report = json.loads((out / "robustness.json").read_text())
    assert set(report["results"]["tiny"]) == {"clean", "pose_1cm_wrong"}
    wrong = report["results"]["tiny"]["pose_1cm_wrong"]
    assert wrong["episodes"] == 2 and wrong["told_camera_error_mm"] == pytest.approx(10.0, abs=0.01)
    assert report["results"]["tiny"]["clean"]["told_camera_error_mm"] == 0.0
    table = (out / "robustness.md").read_text()
    assert table.splitlines()[0] == "| factor (alone, at its `shifted` extreme) | tiny |"
    assert "| pose_1cm_wrong: camera pose known 1 cm wrong | " in table
    first = (out / "tiny" / "clean" / "result.json").stat().st_mtime_ns
    capsys.readouterr()
    assert main([*args, "--rows", "clean", "darker"]) == 0  # clean is read back, darker is run
    assert (out / "tiny" / "clean" / "result.json").stat().st_mtime_ns == first
    assert "| darker: lights at 55%, ambient 60% | " in capsys.readouterr().out
    assert main(["--run", "nameonly", "--out", str(out)]) == 2
    assert main([*args, "--override", "other:perception.crop_size=64"]) == 2


def test_calibrate_writes_a_calibration_and_bad_arguments_are_one_line(tmp_path, capsys):
    path = tmp_path / "cell.json"
    assert calibrate([f"out={path}", "randomization=standard", "seed=3"]) == 0
    printed = json.loads(capsys.readouterr().out)
    calib = Calibration.load(path)
    assert printed["views"] == calib.views >= 5 and printed["error"]["position_mm"] < 3.0
    assert calibrate(["randomization=standard"]) == 2
    assert calibrate([f"out={path}", "randomization=foggy"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "out=PATH.json is required" in err
