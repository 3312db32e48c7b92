"""python -m pharmapick.export: ONNX files and manifest; onnxruntime plans as torch does; the CLIs."""

import json
import subprocess
import sys

import numpy as np
import pytest
from deploy_helpers import plan_args, render_frames

POS_TOL_M, YAW_TOL_RAD = 1e-4, 0.01


def _parity(torch_planner, onnx_planner, frames) -> int:
    same = 0
    for f in frames:
        a = torch_planner.plan(*plan_args(f), table_height=float(f["table_height"][0]))
        b = onnx_planner.plan(*plan_args(f), table_height=float(f["table_height"][0]))
        assert a.reason == b.reason
        if a.best is None:
            continue
        assert b.best.candidate == a.best.candidate
        assert np.abs(np.subtract(b.best.pose[:3], a.best.pose[:3])).max() <= POS_TOL_M
        assert abs(b.best.yaw - a.best.yaw) <= YAW_TOL_RAD
        assert [g.candidate for g in b.grasps] == [g.candidate for g in a.grasps]
        same += 1
    return same


def test_export_writes_checked_files_and_a_manifest(exported, planner):
    from pharmapick.deploy.pack import pretrained_dir
    from pharmapick.perception.detector.model import sha256_of

    manifest = json.loads((exported / "manifest.json").read_text())
    assert set(manifest["files"]) == {"policy.onnx", "detector.onnx", "detector.pt", "detector.json"}
    for name, digest in manifest["files"].items():
        assert sha256_of(exported / name) == digest
    assert manifest["catalogue"] == planner.catalogue.names and manifest["image_size"] == [256, 256]
    assert manifest["crop"] == {
        "crop_size": 64,
        "crop_pool": 2,
        "box_channels": True,
        "spacing_px": 10,
        "max_candidates": 32,
    }
    assert manifest["action_mapping"]["depth_range_m"] == 0.01 and manifest["eval_networks"] == "target"
    assert manifest["parity_max_abs_diff"] <= 1e-4 and {"torch", "onnxruntime"} <= set(manifest["versions"])
    assert manifest["source"] == str(pretrained_dir())
    assert not list(exported.glob(".*tmp*"))


def test_onnxruntime_plans_as_torch_does(exported, planner, frames):
    from pharmapick.deploy import GraspPlanner

    onnx_planner = GraspPlanner.from_export(exported)
    assert onnx_planner.describe()["runtime"] == "onnxruntime"
    assert _parity(planner, onnx_planner, frames) == len(frames)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_critic_ensembles_and_stochastic_actors_export_their_trained_networks(tmp_path, tiny, algo, frames):
    """td3 and sac keep their trained critics in the loss (an ensemble), sac's actor is a TanhNormal: the export
    checks the graph against the agent's own scoring, and plans as torch does."""
    import sys
    from pathlib import Path

    from pharmapick.deploy import GraspPlanner
    from pharmapick.export import export

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "training"))
    from train_helpers import train_in_process

    train_in_process(tmp_path / algo, [*tiny, f"algo={algo}", "perception.crop_size=64"])
    manifest = export(tmp_path / algo, tmp_path / "export")
    assert manifest["algo"] == algo and manifest["parity_max_abs_diff"] <= 1e-4
    torch_planner = GraspPlanner.from_checkpoint(tmp_path / algo)
    assert _parity(torch_planner, GraspPlanner.from_export(tmp_path / "export"), frames[:4]) >= 3


@pytest.mark.slow
def test_onnxruntime_parity_on_60_rendered_frames(exported, planner):
    from pharmapick.deploy import GraspPlanner

    frames = render_frames(planner.source.config, 60, 9_300_000)
    assert _parity(planner, GraspPlanner.from_export(exported), frames) >= 50


def test_an_altered_export_is_refused(exported, tmp_path):
    import shutil

    from pharmapick.deploy import GraspPlanner

    copy = tmp_path / "e"
    shutil.copytree(exported, copy)
    (copy / "policy.onnx").write_bytes((copy / "policy.onnx").read_bytes()[:-10])
    with pytest.raises(ValueError, match="does not match the sha256"):
        GraspPlanner.from_export(copy)
    (copy / "manifest.json").unlink()
    with pytest.raises(FileNotFoundError, match="manifest.json not found"):
        GraspPlanner.from_export(copy)


def test_refinement_is_not_exported_silently(planner):
    import copy
    import dataclasses

    from pharmapick.agents import InferencePolicy

    agent = copy.copy(planner.policy.agent)
    agent.cfg = dataclasses.replace(agent.cfg, refine_samples=8)
    with pytest.raises(ValueError, match="refine_samples=8"):
        InferencePolicy(agent).acting_networks()


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout)


def test_command_lines(tmp_path, frames, planner, capsys):
    from pharmapick.deploy import save_frame

    f = frames[5]
    p = save_frame(tmp_path, "f", f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], float(f["table_height"][0]))
    names = planner.catalogue.names
    out = _cli(
        "pharmapick.deploy",
        "plan",
        "--rgb",
        str(p["rgb"]),
        "--depth",
        str(p["depth"]),
        "--camera",
        str(p["camera"]),
        "--drug",
        names[f["drug"]],
        "--top-k",
        "3",
    )
    assert out.returncode == 0, out.stderr[-1500:]
    plan = json.loads(out.stdout)
    assert (
        plan["reason"] == "ok" and len(plan["grasps"]) == 3 and plan["grasps"][0]["candidate"] == f["candidate_index"]
    )
    from pharmapick.deploy.__main__ import main as deploy_main
    from pharmapick.export import main as export_main

    frame = ["--rgb", str(p["rgb"]), "--depth", str(p["depth"]), "--camera", str(p["camera"])]
    cases = [
        (deploy_main, ["plan", *frame, "--drug", "aspirin_9000"], "unknown drug 'aspirin_9000'"),
        (deploy_main, ["plan", *frame[:4], "--camera", str(tmp_path / "none.json"), "--drug", "x"], "not found"),
        (deploy_main, ["plan", *frame, "--drug", names[0], "--pack", str(tmp_path)], "policy.json"),
        (export_main, ["checkpoint=/nope", f"out={tmp_path}/x"], "does not exist"),
        (export_main, ["out=x"], "both required"),
        (export_main, ["checkpoint=a", "colour=red"], "expected checkpoint=PATH or out=DIR"),
    ]
    assert deploy_main(["frames", "--out", str(tmp_path / "fr"), "--count", "2"]) == 0
    listing = json.loads((tmp_path / "fr" / "frames.json").read_text())
    assert [x["frame"] for x in listing] == ["frame_0000", "frame_0001"] and listing[0]["drug"] in names
    assert (tmp_path / "fr" / "frame_0001_camera.json").is_file()
    for main, argv, message in cases:
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and err.startswith("error:") and err.strip().count("\n") <= 1, err[-800:]
