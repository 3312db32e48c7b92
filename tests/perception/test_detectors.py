"""Detectors on rectangles at known poses: centres within 2 px, angles within 3 deg, oracle vs depth."""

import numpy as np
import pytest

from pharmapick.perception.camera import TopDownCamera
from pharmapick.perception.detectors import (
    ORACLE_EXACT,
    DepthDetector,
    DrugDescriptor,
    Frame,
    OracleDetector,
    OracleErrorModel,
    canonical_box,
)
from pharmapick.perception.grasp_metrics import angle_difference, rect_iou
from pharmapick.perception.synthetic import SceneBox, default_catalogue, random_scene, render_scene

from ._scenes import CAMERA, COLOURS, draw_rects

RECTS = [(70.3, 80.6, 72.0, 34.0, np.deg2rad(25)), (180.0, 170.2, 56.0, 26.0, np.deg2rad(-62))]
CATALOGUE = [DrugDescriptor(tuple(c / 255 for c in col), (0.1, 0.05, 0.03)) for col in COLOURS]


def match(dets, rect):
    return min(dets, key=lambda d: np.hypot(d.cx - rect[0], d.cy - rect[1]))


def assert_pose(det, rect):
    assert np.hypot(det.cx - rect[0], det.cy - rect[1]) < 2.0
    assert np.rad2deg(angle_difference(det.theta, rect[4])) < 3.0
    assert abs(det.w - rect[2]) < 2.0 and abs(det.h - rect[3]) < 2.0


def test_canonical_box_swaps_to_long_side():
    box = canonical_box(1, 2, 10, 30, np.deg2rad(80))
    assert box[2:4] == (30, 10)
    assert np.rad2deg(box[4]) == pytest.approx(-10)


def test_oracle_exact_poses():
    scene = draw_rects(RECTS)
    dets = OracleDetector(ORACLE_EXACT).detect_segmentation(scene["segmentation"], np.array([3, 1]))
    assert [d.slot for d in dets] == [0, 1] and [d.drug for d in dets] == [3, 1]
    for det, rect in zip(dets, RECTS, strict=True):
        assert_pose(det, rect)


def test_depth_detector_poses_and_identity():
    scene = draw_rects(RECTS)
    dets = DepthDetector(CATALOGUE).detect_depth(scene["rgb"], scene["depth"], CAMERA.K)
    assert len(dets) == 2
    for i, rect in enumerate(RECTS):
        det = match(dets, rect)
        assert_pose(det, rect)
        assert det.drug == i and det.confidence > 0.9


def test_oracle_error_model_statistics_and_seed():
    scene = draw_rects(RECTS[:1])
    err = OracleErrorModel(centre_px=1.5, scale=0.05, angle_deg=2.0, miss_prob=0.0)
    det = OracleDetector(err, seed=3)
    boxes = np.array([det.detect_segmentation(scene["segmentation"])[0].box for _ in range(400)])
    assert np.std(boxes[:, 0]) == pytest.approx(1.5, rel=0.15)
    assert np.rad2deg(np.std(boxes[:, 4])) == pytest.approx(2.0, rel=0.15)
    assert np.std(boxes[:, 2] / 72.0) == pytest.approx(0.05, rel=0.2)
    again = OracleDetector(err, seed=3).detect_segmentation(scene["segmentation"])[0].box
    np.testing.assert_array_equal(again, boxes[0])
    never = OracleDetector(OracleErrorModel(miss_prob=1.0))
    assert never.detect_segmentation(scene["segmentation"]) == []


def test_depth_detector_known_failure_touching_boxes_merge():
    touching = [(100.0, 128.0, 60.0, 30.0, 0.0), (160.0, 128.0, 60.0, 30.0, 0.0)]  # share the edge u = 130
    scene = draw_rects(touching)
    dets = DepthDetector(CATALOGUE).detect_depth(scene["rgb"], scene["depth"], CAMERA.K)
    assert len(dets) == 1
    assert dets[0].w == pytest.approx(120.0, abs=2.0)


def test_depth_detector_empty_and_nan():
    scene = draw_rects([])
    assert DepthDetector(CATALOGUE).detect_depth(scene["rgb"], scene["depth"]) == []
    nan = np.full((64, 64, 1), np.nan, np.float32)
    assert DepthDetector(CATALOGUE).detect_depth(np.zeros((64, 64, 3), np.uint8), nan) == []


def test_depth_and_oracle_agree_on_sim_like_scenes():
    catalogue = default_catalogue()
    camera = TopDownCamera(cam_z=0.5)
    rng = np.random.default_rng(7)
    ious, correct, total = [], 0, 0
    for _ in range(10):
        frame = Frame.from_mapping(render_scene(random_scene(rng, catalogue, 4), catalogue, camera))
        oracle = OracleDetector(ORACLE_EXACT)(frame)
        depth = DepthDetector(catalogue)(frame)
        assert len(depth) == len(oracle)
        for o in oracle:
            d = match(depth, o.box)
            ious.append(rect_iou(o.box, d.box))
            correct += d.drug == o.drug
            total += 1
    assert min(ious) > 0.8
    assert correct == total


def test_depth_detector_sees_only_top_of_stack():
    catalogue = default_catalogue()
    boxes = [SceneBox(0.0, 0.0, 0.3, 2), SceneBox(0.0, 0.0, 0.3, 0, stacked_on=0.04)]
    frame = Frame.from_mapping(render_scene(boxes, catalogue, TopDownCamera(cam_z=0.5)))
    dets = DepthDetector(catalogue)(frame)
    assert len(dets) == 1  # the stack is one blob; the top box (drug 0, red) dominates its colour
    assert dets[0].drug == 0


def test_the_detector_registry_builds_each_by_name_and_lists_the_valid_ones():
    from pharmapick.perception.config import DETECTORS, DetectorConfig, make_detector
    from pharmapick.sim.catalogue import Catalogue
    from pharmapick.validation import validate

    assert list(DETECTORS) == ["oracle", "depth", "learned"]
    catalogue = Catalogue()
    oracle = make_detector(DetectorConfig(name="oracle", centre_px=0.0, miss_prob=0.5), catalogue, seed=3)
    assert isinstance(oracle, OracleDetector) and oracle.seed == 3
    assert (oracle.error.centre_px, oracle.error.miss_prob, oracle.error.scale) == (0.0, 0.5, 0.05)
    depth = make_detector(DetectorConfig(name="depth"), catalogue)
    assert isinstance(depth, DepthDetector) and depth.table_from == "geometry"
    assert len(depth.catalogue) == len(catalogue.drugs) > 0
    with pytest.raises(ValueError, match=r"^unknown detector 'yolo'; valid detectors: oracle, depth, learned$"):
        make_detector(DetectorConfig(name="yolo"), catalogue)
    assert [str(v) for v in validate(DetectorConfig(name="yolo"))] == [
        "name=yolo: must be one of oracle, depth, learned"
    ]


def test_a_new_detector_is_one_registered_builder():
    from pharmapick.perception.config import DETECTORS, DetectorConfig, make_detector, register_detector
    from pharmapick.sim.catalogue import Catalogue
    from pharmapick.validation import validate

    @register_detector("exact_test")
    def build(cfg, catalogue, seed):
        return OracleDetector(error=ORACLE_EXACT, seed=seed)

    try:
        cfg = DetectorConfig(name="exact_test")
        assert validate(cfg) == []
        detector = make_detector(cfg, Catalogue(), seed=7)
        frame = Frame(rgb=np.zeros((64, 64, 3), np.uint8), depth=np.ones((64, 64), np.float32))
        frame.segmentation = np.zeros((64, 64), np.int32)
        frame.segmentation[10:30, 20:50] = 1  # one 30 x 20 px box, slot 0
        (det,) = detector(frame)
        assert (det.cx, det.cy, det.w, det.h, det.slot) == pytest.approx((34.5, 19.5, 29.0, 19.0, 0))
    finally:
        DETECTORS.pop("exact_test", None)
    assert validate(cfg)[0].allowed == "must be one of oracle, depth, learned"
