"""Sweep -> replay -> evaluate -> compare on tiny real runs: two seeds trained in-process into one sweep directory,
then each analysis command's ``main`` in this process (their processes' exit status and one-line errors:
tests/test_bad_inputs.py); ``python train.py -m`` with the joblib and submitit launchers in the slow tier."""

import contextlib
import importlib
import io
import json
import shutil
from types import SimpleNamespace

import pytest
from train_helpers import TINY, run_cli, train_in_process

from pharmapick.analysis.evaluate import _new_eval_dir
from pharmapick.recording import read_log


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A sweep directory of two tiny runs, seeds 0 and 1 (what ``-m seed=0,1`` makes, trained in this process)."""
    root = tmp_path_factory.mktemp("sweep")
    for seed in (0, 1):
        train_in_process(root / f"s{seed}", [f"seed={seed}", *TINY])
    return root


def _module(module: str, *args: str) -> SimpleNamespace:
    """``python -m module args`` run in this process: its exit status and what it printed."""
    main = importlib.import_module(module).main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exit_:
            code = exit_.code
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def test_replay_agrees_with_the_training_log(sweep):
    run = sweep / "s0"
    proc = _module("pharmapick.replay", str(run), "--json", "--plot", str(run / "curve.png"))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 36  # 32 training attempts + 2 evaluations x 2 episodes
    assert summary["phases"] == {"eval": 4, "train": 32}

    def logged(name, per_row):
        path = next(run.glob(f"logs/**/scalars/{name}.csv"))
        return sum(float(line.split(",")[1]) * per_row for line in path.read_text().split())

    successes = logged("train/success_rate", 8) + logged("eval/success_rate", 2)  # batches of 8, evals of 2
    assert round(summary["success_rate"] * 36) == round(successes)
    assert (run / "curve.png").stat().st_size > 0
    assert {"success_rate", "mispicks", "by_drug"} <= set(summary)


def test_replay_reads_a_truncated_copy(sweep, tmp_path):
    src = sweep / "s0" / "episodes.mcap"
    cut = tmp_path / "cut.mcap"
    data = src.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    proc = _module("pharmapick.replay", str(cut), "--json")
    assert proc.returncode == 0, proc.stderr
    n = json.loads(proc.stdout.strip().splitlines()[-1])["episodes"]
    assert 0 < n < 36


def test_evaluate_prints_the_json_keys(sweep, tmp_path):
    proc = _module(
        "pharmapick.evaluate", f"checkpoint={sweep / 's1'}", "episodes=3", f"out={tmp_path}", "perception.crop_size=32"
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("success_rate", "ci95", "mispicks", "cornell_accuracy", "suction_point_accuracy", "attempts_per_s"):
        assert key in out
    assert out["episodes"] == 3 and len(out["ci95"]) == 2 and out["ci95"][0] <= out["success_rate"] <= out["ci95"][1]
    assert sum(row["episodes"] for row in out["per_drug"].values()) == 3
    assert sum(row["successes"] for row in out["per_drug"].values()) == round(3 * out["success_rate"])
    assert (tmp_path / "episodes.mcap").stat().st_size > 0


@pytest.mark.slow
def test_evaluate_with_workers_reports_what_one_process_reports(sweep, tmp_path):
    reports = {}
    for n in (0, 2):
        args = [f"checkpoint={sweep / 's1'}", "episodes=5", f"out={tmp_path / str(n)}", "perception.crop_size=32"]
        proc = _module("pharmapick.evaluate", *args, f"workers={n}")
        assert proc.returncode == 0, proc.stderr
        reports[n] = json.loads(proc.stdout.strip().splitlines()[-1])
    for report in reports.values():
        report.pop("attempts_per_s"), report.pop("mcap")
    assert reports[2] == reports[0] and reports[0]["episodes"] == 5
    outcomes = [[e.outcome for e in read_log(tmp_path / str(n) / "episodes.mcap").episodes] for n in (0, 2)]
    assert outcomes[1] == outcomes[0] and len(outcomes[0]) == 5  # every attempt recorded, in episode order
    before = (tmp_path / "0" / "result.json").read_bytes()
    for command, bad, message in (
        ("pharmapick.evaluate", "workers=-1", "workers"),
        ("pharmapick.analysis.diagnose", "workers=2", "evaluate's option"),
        ("pharmapick.evaluate", f"out={tmp_path / '0'}", "already holds result.json and episodes.mcap"),
    ):
        proc = _module(command, f"checkpoint={sweep / 's1'}", bad)
        last = proc.stderr.strip().splitlines()[-1]
        assert proc.returncode == 2 and last.startswith("error:") and message in last, proc.stderr
    assert (tmp_path / "0" / "result.json").read_bytes() == before


def test_evaluate_without_recording_writes_no_mcap_and_each_evaluation_gets_its_own_directory(sweep, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(sweep / "s1", run)
    proc = _module(
        "pharmapick.evaluate", f"checkpoint={run}", "episodes=2", "perception.crop_size=32", "recording.mode=off"
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["mcap"] is None and out["episodes"] == 2
    (made,) = (run / "eval").iterdir()
    assert sorted(p.name for p in made.iterdir()) == ["result.json"]
    # Two evaluations started in the same second: the second gets a directory of its own.
    first, second = _new_eval_dir(run / "eval"), _new_eval_dir(run / "eval")
    assert first != second and first.is_dir() and second.is_dir() and not any(second.iterdir())


def test_diagnose_tells_policy_from_action_space_bound(sweep):
    proc = _module(
        "pharmapick.analysis.diagnose", f"checkpoint={sweep / 's1'}", "episodes=3", "perception.crop_size=32"
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])["per_drug"]
    assert report["all"]["episodes"] == 3 and sum(r["episodes"] for k, r in report.items() if k != "all") == 3
    # The oracle grasp mapped into the candidates is what scripted grasps achieve (1.00 in bench env).
    assert report["all"]["bound_success"] >= 2 / 3 and report["all"]["bound_reachable_rate"] == 1.0
    for key in ("median_along_mm", "nx_std", "best_candidate_rate", "mean_action_gap"):
        assert report["all"][key] >= 0


def test_evaluate_held_out_scene_and_bad_input(sweep, tmp_path):
    proc = _module(
        "pharmapick.evaluate",
        f"checkpoint={sweep / 's0'}",
        "episodes=2",
        "env=multi_drug_heldout",
        "detector=oracle",
        f"out={tmp_path}",
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["scene"] == "multi_drug_heldout"
    proc = _module("pharmapick.evaluate", f"checkpoint={tmp_path / 'missing'}")
    assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1].startswith("error:")
    for bad, message in (
        ("foo.bar=1", "Key 'foo' not in 'TrainConfig'"),
        ("algo=td3", "the algorithm is the checkpoint's"),
        ("recording.mode=sometimes", "recording.mode"),
    ):
        proc = _module("pharmapick.evaluate", f"checkpoint={sweep / 's0'}", bad)
        last = proc.stderr.strip().splitlines()[-1]
        assert proc.returncode == 2 and last.startswith("error:") and message in last, proc.stderr
        assert "Traceback" not in proc.stderr


def test_compare_writes_report_and_plot(sweep, tmp_path):
    shutil.copytree(sweep, tmp_path / "runs")
    proc = _module("pharmapick.compare", str(tmp_path / "runs"), "--out", str(tmp_path / "report"))
    assert proc.returncode == 0, proc.stderr
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| self_ddpg | multi_drug | 2 |" in report
    assert (tmp_path / "report" / "success_vs_attempts.png").stat().st_size > 1000
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["self_ddpg/multi_drug"]["seeds"] == [0, 1]


@pytest.mark.slow
def test_submitit_local_launcher(tmp_path):
    root = tmp_path / "submitit"
    run_cli(
        ["-m", "hydra/launcher=submitit_local", "seed=0", f"hydra.sweep.dir={root}", "hydra.sweep.subdir=s0", *TINY]
    )
    assert (root / "s0" / "checkpoints" / "last").is_file()
