"""GraspPlanner: the evaluation policy's choice on camera frames, ranked grasps, reasons, bad frames, packs, devices."""

import json
import subprocess
import sys

import numpy as np
import pytest
from deploy_helpers import finite, plan_args


def test_best_grasp_is_what_the_evaluation_policy_executes(planner, frames):
    """On rendered frames the planner's best grasp is the evaluation episode's: the same candidate and the same
    world pose (the episode's grasp pose, as the action mapping sent it to the simulator)."""
    planned = 0
    for f in frames:
        plan = planner.plan(*plan_args(f), table_height=float(f["table_height"][0]))
        assert plan.reason == "ok", plan.reason
        assert plan.best.candidate == f["candidate_index"]
        np.testing.assert_allclose(plan.best.pose, f["grasp_pose"], atol=1e-5)
        planned += 1
    assert planned == len(frames) == 12


def test_top_k_best_first_with_their_sources(planner, frames):
    f = frames[0]
    plan = planner.plan(*plan_args(f), top_k=5)
    assert plan.reason == "ok" and len(plan.grasps) == 5 and plan.candidates >= 5 and plan.detections >= 1
    qs = [g.q for g in plan.grasps]
    assert qs == sorted(qs, reverse=True)
    assert len({g.candidate for g in plan.grasps}) == 5
    for g in plan.grasps:
        assert -1 <= min(g.action) and max(g.action) <= 1 and finite(g.pose) and len(g.candidate_box) == 5
        assert 0.0 < g.z - float(f["table_height"][0]) < 0.2  # on a pack, above the table
    assert plan.detection["confidence"] > 0.5
    d = plan.to_dict()
    assert json.loads(json.dumps(d))["grasps"][0]["pose"] == list(plan.best.pose)
    assert set(d["ms"]) == {"perception", "policy", "mapping", "total"}
    # without the table height a plane is fitted to the depth: the same best candidate here
    assert planner.plan(*plan_args(f), top_k=1).best.candidate == plan.best.candidate
    assert planner.plan(*plan_args(f), top_k=1).best == plan.best


def test_drug_not_seen_and_no_depth_give_an_empty_plan_with_the_reason(planner, frames):
    f = frames[1]
    absent = [i for i in range(len(planner.catalogue)) if i not in set(f["box_drug"].tolist())]
    plan = planner.plan(f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], planner.catalogue.names[absent[0]])
    assert plan.grasps == [] and plan.reason == "target_not_detected" and plan.detections >= 1
    nan = np.full_like(f["depth"], np.nan)
    plan = planner.plan(f["rgb"], nan, f["intrinsics"], f["extrinsics"], f["drug"])
    assert plan.grasps == [] and plan.reason == "no_depth"


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: {**a, "rgb": a["rgb"][..., :2]}, "rgb must be"),
        (lambda a: {**a, "rgb": a["rgb"].astype(np.float32)}, "uint8"),
        (lambda a: {**a, "depth": a["depth"][:-1]}, "depth must be"),
        (lambda a: {**a, "depth": np.where(np.indices(a["depth"].shape)[0] == 5, np.inf, a["depth"])}, "infinite"),
        (lambda a: {**a, "depth": -a["depth"]}, "negative"),
        (lambda a: {**a, "depth": (a["depth"] * 1000).astype(np.uint16)}, "float metres"),
        (lambda a: {**a, "intrinsics": np.eye(4)}, "3x3"),
        (lambda a: {**a, "extrinsics": a["extrinsics"] * 2}, "rigid"),
        (lambda a: {**a, "extrinsics": np.full((4, 4), np.nan)}, "finite 4x4"),
        (lambda a: {**a, "drug": "aspirin_9000"}, "unknown drug 'aspirin_9000'"),
        (lambda a: {**a, "drug": 99}, "outside the catalogue"),
        (lambda a: {**a, "top_k": 0}, "top_k"),
        (lambda a: {**a, "rgb": a["rgb"][:128], "depth": a["depth"][:128]}, "trained on 256x256"),
    ],
)
def test_bad_frames_are_one_line_errors(planner, frames, change, message):
    f = frames[2]
    args = dict(rgb=f["rgb"], depth=f["depth"], intrinsics=f["intrinsics"], extrinsics=f["extrinsics"], drug=f["drug"])
    with pytest.raises(ValueError, match=message) as err:
        planner.plan(**change(args))
    assert "\n" not in str(err.value)


def test_importing_deploy_needs_no_simulator(tmp_path, frames):
    """With robosuite and MuJoCo made unimportable, the package imports, loads the shipped policy and plans a frame
    read from files; a plain import pulls in no robosuite and no pharmapick env or simulation module."""
    from pharmapick.deploy import save_frame

    f = frames[3]
    save_frame(tmp_path, "f", f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], float(f["table_height"][0]))
    code = f"""
import sys, json
sys.modules['mujoco'] = None
sys.modules['robosuite'] = None
import pharmapick.deploy
inside = ('robosuite', 'pharmapick.envs', 'pharmapick.sim.task', 'pharmapick.sim.robots',
          'pharmapick.training.factories')
loaded = [m for m, module in sys.modules.items() if module is not None and m.startswith(inside)]
from pharmapick.deploy import GraspPlanner, load_frame
fr = load_frame(r'{tmp_path}/f_rgb.png', r'{tmp_path}/f_depth.png', r'{tmp_path}/f_camera.json')
planner = GraspPlanner.from_pretrained()
plan = planner.plan(fr.rgb, fr.depth, fr.K, fr.T_world_cam, {f["drug"]}, table_height=fr.table_height)
print(json.dumps({{'reason': plan.reason, 'candidate': plan.best.candidate, 'loaded': loaded}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    # the PNG round trip keeps the choice; a plain import loads no simulator and no pharmapick env or task module
    assert got == {"reason": "ok", "candidate": f["candidate_index"], "loaded": []}


def test_frames_round_trip_and_resize(tmp_path, frames):
    from pharmapick.deploy import load_frame, resize_frame, save_frame
    from pharmapick.perception.camera import pixel_to_world

    f = frames[4]
    save_frame(tmp_path, "f", f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"], 0.8)
    fr = load_frame(tmp_path / "f_rgb.png", tmp_path / "f_depth.png", tmp_path / "f_camera.json")
    assert (fr.rgb == f["rgb"]).all() and fr.table_height == 0.8
    ok = np.isfinite(f["depth"]) & (f["depth"] > 0)
    assert np.nanmax(np.abs(fr.depth[ok] - f["depth"][ok])) <= 0.0005  # 1 mm units
    np.testing.assert_allclose(fr.K, f["intrinsics"], rtol=1e-6)
    rgb2, depth2, K2 = resize_frame(fr.rgb, fr.depth, fr.K, (512, 512))
    assert rgb2.shape == (512, 512, 3) and depth2.shape == (512, 512)
    # the same world point from a pixel centre and from its 2x2 block's centre in the resized frame
    p1 = pixel_to_world(np.array(100.0), np.array(60.0), np.array(0.9), fr.K, fr.T_world_cam)
    p2 = pixel_to_world(np.array(200.5), np.array(120.5), np.array(0.9), K2, fr.T_world_cam)
    np.testing.assert_allclose(p1, p2, atol=1e-9)


def test_bad_frame_files_are_one_line_errors(tmp_path, frames):
    from pharmapick.deploy import load_frame, save_frame

    f = frames[4]
    paths = save_frame(tmp_path, "f", f["rgb"], f["depth"], f["intrinsics"], f["extrinsics"])
    (tmp_path / "bad.json").write_text('{"K": [[1, 0], [0, 1]], "T_world_cam": 3}')
    (tmp_path / "nok.json").write_text('{"T_world_cam": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}')
    (tmp_path / "broken.json").write_text("{")
    (tmp_path / "garbage.png").write_bytes(b"not an image")
    cases = [
        ((paths["rgb"], paths["depth"], tmp_path / "bad.json"), ValueError, "K must be 3x3"),
        ((paths["rgb"], paths["depth"], tmp_path / "nok.json"), ValueError, "needs K"),
        ((paths["rgb"], paths["depth"], tmp_path / "broken.json"), ValueError, "not valid JSON"),
        ((tmp_path / "garbage.png", paths["depth"], paths["camera"]), ValueError, "not a PNG/JPEG"),
        ((paths["rgb"], paths["rgb"], paths["camera"]), ValueError, "16-bit single-channel"),
        ((paths["rgb"], tmp_path / "missing.png", paths["camera"]), FileNotFoundError, "missing.png not found"),
    ]
    for args, kind, message in cases:
        with pytest.raises(kind, match=message):
            load_frame(*args)


def test_policy_packs_checked_and_written_whole(tmp_path):
    from pharmapick.deploy.pack import load_pack, pack_info, pretrained_dir

    info = pack_info()
    assert info["evaluation"]["episodes"] == 400 and info["evaluation"]["success_rate"] >= 0.95
    assert info["source"]["trained_by"].startswith("python train.py")
    assert (pretrained_dir() / "policy.pt").stat().st_size <= 10 * 2**20
    import shutil

    copy = tmp_path / "pack"
    shutil.copytree(pretrained_dir(), copy)
    data = bytearray((copy / "policy.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (copy / "policy.pt").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match the sha256"):
        load_pack(copy)
    (copy / "policy.pt").unlink()
    with pytest.raises(FileNotFoundError, match="policy.pt not found"):
        load_pack(copy)


def test_pack_of_a_training_checkpoint_plans_like_the_checkpoint(tmp_path, tiny_run, frames):
    from pharmapick.deploy import GraspPlanner
    from pharmapick.deploy.pack import write_pack

    write_pack(tiny_run, tmp_path / "p")
    a, b = GraspPlanner.from_checkpoint(tiny_run), GraspPlanner.from_pretrained(tmp_path / "p")
    assert a.algo == b.algo == "self_ddpg"
    for f in frames[:3]:
        pa, pb = a.plan(*plan_args(f)), b.plan(*plan_args(f))
        assert pa.to_dict()["grasps"] == pb.to_dict()["grasps"]
    assert not list((tmp_path / "p").glob(".*tmp*"))


def test_devices():
    import torch

    from pharmapick.devices import resolve_device

    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ValueError, match="must be one of auto, cpu, cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA device here; use cpu or auto"):
            resolve_device("cuda")
