"""The cell's ChArUco calibration (issue 35): the tote's camera, 1.05 m above the table, calibrated as well as the
default cell's; the corner refinement it needs; the levers' one-line errors."""

import cv2
import numpy as np
import pytest

from pharmapick.bench.calibration import LEGACY
from pharmapick.sim.calibration import BOARD, Method, _board, refine_corners
from pharmapick.training.config import compose_config
from pharmapick.training.factories import make_base_env


def test_the_first_tote_evaluation_cell_is_calibrated_within_the_target():
    """Seed 1,000,000 (the first evaluation cell) under ``standard`` logged 4.69 mm before issue 35; the target is
    <= 1.5 mm and <= 0.1 degree. The calibration is the one an evaluation's first picture makes (env.reset)."""
    cfg = compose_config(["env=tote", "catalogue=generated", "randomization=standard"])
    env = make_base_env(cfg, 1_000_000)
    try:
        env.reset()
        sensing = env.task.sensing
        calib = sensing.calibration
        again = sensing.estimate_calibration()  # what bench calibration measures: the same calibration
        before = sensing.estimate_calibration(LEGACY)
        fixture_mm = float(np.linalg.norm(env.task.placement.cell.fixture) * 1000)
    finally:
        env.close()
    e = calib.error
    assert calib.views == 6 and calib.reprojection_px < 0.2
    assert e["position_mm"] <= 1.5 and e["rotation_deg"] <= 0.1 and e["focal_pct"] < 0.1
    assert e["position_mm"] < fixture_mm + 0.3  # the board fixture's own offset is most of what is left
    assert np.array_equal(again.T_world_cam, calib.T_world_cam) and np.array_equal(again.K, calib.K)
    assert 4.0 < before.error["position_mm"] < 5.5  # the calibration before: 4.69 mm on this cell


def test_refined_charuco_corners_lie_on_the_true_corners():
    """On the board's own image (squares 40 px, corners on pixel boundaries), the refined corners are within 0.01 px
    of the true ones (pixel centres at integers); the detector's own are ~0.5 px off in OpenCV 4.12."""
    board = _board()
    sq = BOARD["squares"]
    img = board.generateImage((sq[0] * 40, sq[1] * 40), marginSize=0, borderBits=1)
    img = cv2.copyMakeBorder(img, 10, 10, 10, 10, cv2.BORDER_CONSTANT, value=255)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
    assert ids is not None and len(ids) == (sq[0] - 1) * (sq[1] - 1)
    refined = refine_corners(img, corners, 2)
    obj, im = board.matchImagePoints(refined, ids)
    truth = 10 + obj.reshape(-1, 3)[:, :2] / BOARD["square_m"] * 40 - 0.5
    assert np.abs(im.reshape(-1, 2) - truth).max() < 0.01


def test_a_bad_calibration_method_is_one_line():
    with pytest.raises(ValueError, match="views raised|legacy"):
        Method(views="flat")
    with pytest.raises(ValueError, match="subpix >= 0"):
        Method(subpix=-1)
