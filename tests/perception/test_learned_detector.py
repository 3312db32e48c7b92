"""The learned detector: exact labels, the data-set command, a tiny training run that learns, the config path."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from pharmapick.detector_data import main as data_main
from pharmapick.detector_data import render_scene
from pharmapick.envs.stack import make_perception_env
from pharmapick.perception.camera import TopDownCamera
from pharmapick.perception.config import DetectorConfig, PerceptionConfig
from pharmapick.perception.detector.data import top_face_corners, true_boxes
from pharmapick.perception.detector.metrics import match_frame
from pharmapick.perception.detector.model import (
    OFFSET_SCALE_PX,
    SIZE_SCALE_PX,
    DetectorNetConfig,
    DrugSegNet,
    LearnedDetector,
    fused_for_inference,
    load_detector_net,
)
from pharmapick.perception.detector.train import DetectorData, _transform, batch_targets, evaluate, train
from pharmapick.perception.detectors import ORACLE_EXACT, Detection, OracleDetector
from pharmapick.perception.grasp_metrics import rect_iou
from pharmapick.training.config import compose_config

ROOT = Path(__file__).resolve().parents[2]


def test_true_box_of_a_flat_box_is_its_projected_top_face():
    """A 100 x 50 x 20 mm box yawed 30 deg at the image centre, 0.68 m below the camera (top face): 406 px focal."""
    cam = TopDownCamera(width=256, height=256, fovy_deg=35.0, cam_z=0.70)  # the table at world z = 0
    K, T = cam.K, cam.T_world_cam
    yaw = np.deg2rad(30.0)
    pose = np.array([[0.0, 0.0, 0.01, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]])
    cx, cy, w, h, theta = true_boxes(top_face_corners(pose, np.array([[0.1, 0.05, 0.02]]), K, T))[0]
    f = K[0, 0]
    depth_top = 0.70 - 0.02  # camera above the table minus the box height
    assert (cx, cy) == pytest.approx((127.5, 127.5), abs=1e-3)
    assert w == pytest.approx(0.1 * f / depth_top, rel=1e-3) and h == pytest.approx(0.05 * f / depth_top, rel=1e-3)
    # world yaw +30 deg about +z is -30 deg in the image (v points down, the camera is turned over)
    assert abs(np.rad2deg(theta)) == pytest.approx(30.0, abs=0.01)


def test_data_set_command_writes_exact_labels(tmp_path):
    out = tmp_path / "data"
    assert data_main([str(out), "--scenes", "multi_drug", "clutter", "--images", "3", "--seed", "7", "--quiet"]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scenes"]["multi_drug"]["seed"] == 7 and meta["scenes"]["clutter"]["seed"] == 8
    with np.load(out / "multi_drug.npz") as z:
        assert z["x"].shape == (3, 4, 128, 128) and z["x"].dtype == np.uint8
        assert z["cells"].shape == (3, 64, 64)
        assert ((z["drugs"] >= 0).sum(1) == 4).all()  # four packs per multi_drug scene, the rest padding
        for i in range(3):  # separated packs: every pack labels cells, its top face is seen whole
            assert set(np.unique(z["cells"][i])) == {0, 1, 2, 3, 4}
            area = z["boxes"][i, :4, 2] * z["boxes"][i, :4, 3]
            assert np.all(np.abs(z["visible_px"][i, :4] / area - 1) < 0.08)
            assert z["x"][i, 3].max() >= 15  # height channel in mm: the packs are 15-40 mm tall
    with np.load(out / "clutter.npz") as z:
        assert ((z["drugs"] >= 0).sum(1) == 9).all()
        area = z["boxes"][..., 2] * z["boxes"][..., 3]
        frac = z["visible_px"] / np.maximum(area, 1)
        assert (frac[z["drugs"] >= 0] < 0.9).any()  # some packs lie partly under others
    # the same seed renders the same scenes (bit-identical labels)
    again = render_scene("multi_drug", 7, 3, progress=False)
    with np.load(out / "multi_drug.npz") as z:
        np.testing.assert_array_equal(again["boxes"], z["boxes"])
        np.testing.assert_array_equal(again["cells"], z["cells"])


def test_match_frame_counts_identity_and_iou():
    boxes = np.array([[50, 50, 40, 20, 0.0], [150, 150, 40, 20, 0.5]], np.float32)
    drugs, vis = np.array([1, 2]), np.array([800, 10])  # the second pack is hidden (< 20 px visible)
    right = Detection(52, 50, 40, 20, 0.0, drug=1)
    m = match_frame([right, Detection(52, 50, 40, 20, 0.0, drug=1)], boxes, drugs, vis, target=0)
    assert m.found.tolist() == [True] and m.target_found and m.unmatched == 1  # one pack, one duplicate
    m = match_frame([Detection(52, 50, 40, 20, 0.0, drug=3)], boxes, drugs, vis, target=0)
    assert m.found.tolist() == [False] and m.best_iou[0] == pytest.approx(rect_iou(boxes[0], right.box))
    m = match_frame([Detection(50, 50, 40, 20, np.pi / 2, drug=1)], boxes, drugs, vis, target=1)
    assert m.found.tolist() == [False] and m.best_iou[0] == pytest.approx(1 / 3, abs=0.01) and m.target_found is None


@pytest.mark.slow
def test_a_tiny_detector_learns_a_few_images():
    """Four clutter renders, 250 steps of a narrow net: the loss falls, cells get their drug, packs are found."""
    torch.manual_seed(0)
    data = DetectorData.from_arrays(render_scene("clutter", 3, 4, progress=False))
    net = DrugSegNet(DetectorNetConfig(widths=(8, 16, 32)))
    before = evaluate(net, data)
    history = train(net, data, epochs=250, batch_size=4, lr=1e-2, progress=False)
    after = evaluate(net, data)
    assert history[-1]["loss"] < 0.25 * history[0]["loss"]
    with torch.no_grad():
        logits = net.split(net.eval()(data.x))[0]
    t = batch_targets(data.cells, data.boxes, data.drugs)
    fg_acc = (logits.argmax(1)[t["fg"]] == t["cls"][t["fg"]]).float().mean().item()
    assert fg_acc > 0.3  # the drug under each visible top-face cell (chance: 0.1)
    assert before["accuracy"] == 0.0 and after["accuracy"] >= 0.25


@pytest.fixture(scope="module")
def two_clutter_frames():
    return DetectorData.from_arrays(render_scene("clutter", 5, 2, progress=False))


@pytest.mark.parametrize("k", range(8))
def test_flips_transform_the_labels_exactly(two_clutter_frames, k):
    """After each of the 8 symmetries every labelled cell still lies inside its pack's (transformed) box."""
    data = two_clutter_frames
    x, cells, boxes = _transform(data.x, data.cells, data.boxes, k)
    t = batch_targets(cells, boxes, data.drugs)
    off = t["reg"][..., :2][t["fg"]] * OFFSET_SCALE_PX  # box centre - cell centre, pixels
    theta = boxes[torch.arange(2).view(2, 1, 1).expand_as(cells), (cells - 1).clamp(min=0)][..., 4][t["fg"]]
    along = off[:, 0] * torch.cos(theta) + off[:, 1] * torch.sin(theta)
    across = -off[:, 0] * torch.sin(theta) + off[:, 1] * torch.cos(theta)
    size = torch.exp(t["reg"][..., 2:4][t["fg"]]) * SIZE_SCALE_PX
    assert (along.abs() <= size[:, 0] / 2 + 2).all() and (across.abs() <= size[:, 1] / 2 + 2).all()
    assert (x[:, 3, 1::2, 1::2][cells > 0] > 0).float().mean() > 0.95  # the height channel moved with the labels


def test_shipped_weights_detect_multi_drug_packs_like_the_oracle():
    """The shipped weights (perception/detector/weights) on fresh separated scenes: right drug, tight boxes."""
    from pharmapick.detector_data import labelled_frames

    det = LearnedDetector(load_detector_net())
    oracle = OracleDetector(error=ORACLE_EXACT)
    found, ious = [], []
    for lf in labelled_frames("multi_drug", 11, 6):
        dets = det(lf.frame)
        m = match_frame(dets, lf.boxes, lf.drugs, lf.visible_px, lf.target)
        found += m.found.tolist()
        ious += m.best_iou.tolist()
        assert len(oracle(lf.frame)) == 4
        for d in dets:  # the visible top face comes with each detection and lies inside its box
            mask = d.visible_mask(256, 256)
            assert d.visible_px > 0 and mask.sum() == pytest.approx(d.visible_px, rel=0.2)
    assert np.mean(found) >= 0.95 and np.median(ious) > 0.8


def test_fast_inference_copy_equals_the_network():
    net = load_detector_net()
    x = torch.randint(0, 256, (2, 4, 128, 128), dtype=torch.uint8)
    with torch.no_grad():
        ref = net(x)
        fast = fused_for_inference(net)(x.contiguous(memory_format=torch.channels_last))
    assert torch.allclose(fast, ref, atol=1e-4, rtol=1e-4)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused_for_inference(net).modules())


def test_detector_learned_composes_and_builds_the_stacked_env():
    cfg = compose_config(["detector=learned", "env=multi_drug"])
    assert cfg.perception.detector.name == "learned" and cfg.perception.detector.weights is None
    env = make_perception_env("multi_drug", seed=0, perception=PerceptionConfig(detector=DetectorConfig("learned")))
    try:
        assert isinstance(env.transform[0].detector, LearnedDetector)
        check_env_specs(env)
        oks = [bool(env.reset()["perception_ok"]) for _ in range(4)]
        assert all(oks)
    finally:
        env.close()


def test_detector_bench_reports_its_keys(capsys):
    from pharmapick.bench.__main__ import main as bench_main

    threads = torch.get_num_threads()
    try:
        assert bench_main(["detector", "--json", "--scene", "multi_drug", "--images", "4", "--warmup", "1"]) == 0
    finally:
        torch.set_num_threads(threads)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["images"] == 4 and out["visible_packs"] == 16 and out["threads"] == 1
    assert out["accuracy"] >= 0.9 and out["target_accuracy"] >= 0.75 and out["median_iou"] > 0.8
    assert out["p95_ms"] >= out["p50_ms"] > 0 and out["images_per_s"] > 0


def test_train_and_evaluate_with_the_learned_detector(tmp_path):
    """train.py and python -m pharmapick.evaluate run end to end with detector=learned on clutter."""
    from train_helpers import TINY, train_in_process

    run_dir = tmp_path / "run"
    train_in_process(run_dir, ["env=clutter", "detector=learned", *TINY])
    cfg = (run_dir / "config.yaml").read_text()
    assert "name: learned" in cfg
    from pharmapick.analysis.evaluate import main as evaluate_main

    argv = [f"checkpoint={run_dir}", "episodes=4", "env=clutter", "detector=learned", f"out={tmp_path / 'eval'}"]
    assert evaluate_main(argv) == 0
    result = json.loads((tmp_path / "eval" / "result.json").read_text())
    assert result["episodes"] == 4 and result["scene"] == "clutter"


@pytest.mark.parametrize(
    ("command", "argv", "message"),
    [
        ("data", ["{tmp}/d", "--images", "0"], "argument --images: 0: must be >= 1"),
        ("data", ["{tmp}/d", "--scenes", "kitchen"], "argument --scenes: kitchen: must be one of clutter, multi_drug"),
        ("data", ["{tmp}/d", "--scenes", "clutter", "multi_drug", "--images", "1", "2", "3"], "give one count or one"),
        ("train", ["{tmp}"], "no <scene>.npz in"),
        ("train", ["{tmp}", "--epochs", "0"], "argument --epochs: 0: must be >= 1"),
    ],
)
def test_bad_data_and_training_arguments_are_one_line_errors(tmp_path, capsys, command, argv, message):
    from pharmapick.perception.detector.train import main as train_main

    main = {"data": data_main, "train": train_main}[command]
    try:
        code = main([a.format(tmp=tmp_path) for a in argv])
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0]
    assert not (tmp_path / "d").exists()


def test_a_full_resolution_network_round_trips_and_decodes_in_camera_pixels(tmp_path):
    """input_downsample=1: the network sees the 256 x 256 picture and predicts on 128 x 128 cells of 2 px; its shape
    is saved beside the weights, and decoding puts a pack's box in camera pixels as at the default resolution."""
    from pharmapick.perception.detector.model import decode, save_detector_net

    net = DrugSegNet(DetectorNetConfig(n_drugs=1, input_downsample=1))
    assert net.cfg.stride == 2 and DetectorNetConfig().stride == 4
    save_detector_net(net, tmp_path / "full.pt")
    again = load_detector_net(tmp_path / "full.pt")
    assert again.cfg.input_downsample == 1
    out = again(torch.zeros(1, 4, 256, 256, dtype=torch.uint8))
    assert out.shape[-2:] == (128, 128)
    for stride in (2, 4):  # one 40 x 20 px pack centred at (100.5, 60.5), its cells voting for the centre
        n = 256 // stride
        logits = np.zeros((2, n, n), np.float32)
        logits[0] = 5.0
        v, u = np.mgrid[0:n, 0:n] * stride + (stride - 1) / 2
        inside = (np.abs(u - 100.5) < 20) & (np.abs(v - 60.5) < 10)
        logits[1][inside] = 10.0
        offset = np.stack([(100.5 - u) / OFFSET_SCALE_PX, (60.5 - v) / OFFSET_SCALE_PX]).astype(np.float32)
        size = np.stack([np.full((n, n), np.log(40 / SIZE_SCALE_PX)), np.full((n, n), np.log(20 / SIZE_SCALE_PX))])
        angle = np.stack([np.ones((n, n)), np.zeros((n, n))]).astype(np.float32)
        (det,) = decode(logits, offset, size.astype(np.float32), angle, stride=stride)
        assert (det.cx, det.cy, det.w, det.h) == pytest.approx((100.5, 60.5, 40, 20), abs=0.01)
        assert det.visible_px == pytest.approx(800, rel=0.2) and det.visible_mask(256, 256).sum() == det.visible_px


def test_the_data_set_command_renders_full_resolution_inputs(tmp_path):
    out = tmp_path / "full"
    argv = [str(out), "--scenes", "multi_drug", "--images", "2", "--seed", "7", "--input-downsample", "1", "--quiet"]
    assert data_main(argv) == 0
    with np.load(out / "multi_drug.npz") as z:
        assert z["x"].shape == (2, 4, 256, 256) and z["cells"].shape == (2, 128, 128)
        half = render_scene("multi_drug", 7, 2, progress=False)  # the default: half resolution, same scenes
        np.testing.assert_array_equal(z["boxes"], half["boxes"])
        assert set(np.unique(z["cells"][0])) == set(np.unique(half["cells"][0]))
    data = DetectorData([out])
    assert data.input_downsample == 1
    t = batch_targets(data.cells, data.boxes, data.drugs)  # offsets at 2 px cells point at the packs' centres
    off = t["reg"][..., :2][t["fg"]] * OFFSET_SCALE_PX
    assert off.abs().max() < 60
