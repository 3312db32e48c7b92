"""Grasp metrics on hand-computed cases."""

import numpy as np
import pytest

from pharmapick.perception.grasp_metrics import (
    angle_difference,
    cornell_success,
    quat_to_yaw,
    rect_iou,
    suction_point_success,
    world_top_face_rect,
)


def test_rect_iou_hand_computed():
    a = np.array([0.0, 0.0, 10.0, 10.0, 0.0])
    assert rect_iou(a, a) == pytest.approx(1.0)
    assert rect_iou(a, [5.0, 0.0, 10.0, 10.0, 0.0]) == pytest.approx(50 / 150)  # half overlap
    assert rect_iou(a, [0.0, 0.0, 10.0, 10.0, np.pi / 4]) == pytest.approx(1 / np.sqrt(2), abs=1e-5)  # octagon
    assert rect_iou(a, [30.0, 0.0, 10.0, 10.0, 0.0]) == 0.0
    assert rect_iou(a, [0.0, 0.0, 20.0, 5.0, 0.0]) == pytest.approx(50 / 150)  # cross: 10x5 over 100+100-50


def test_rect_iou_metric_scale():
    a = np.array([0.01, 0.02, 0.1, 0.05, 0.0])
    b = np.array([0.03, 0.02, 0.1, 0.05, 0.0])
    assert rect_iou(a, b, scale=1000.0) == pytest.approx(0.08 * 0.05 / (2 * 0.005 - 0.004), rel=1e-4)


def test_angle_difference_modulo_pi():
    assert np.rad2deg(angle_difference(np.deg2rad(10), np.deg2rad(170))) == pytest.approx(20.0)
    assert np.rad2deg(angle_difference(0.3, 0.3 + np.pi)) == pytest.approx(0.0, abs=1e-9)


def test_cornell_rules():
    truth = np.array([50.0, 50.0, 40.0, 20.0, 0.0])
    assert cornell_success(truth, truth)
    assert cornell_success(np.r_[truth[:4], truth[4] + np.pi], truth)  # half turn is the same rectangle
    assert cornell_success(np.r_[truth[:4], np.deg2rad(29)], truth)
    assert not cornell_success(np.r_[truth[:4], np.deg2rad(31)], truth)
    # IoU 0.2 < 0.25: a 40x20 shifted by 40*2/3 along w -> overlap (40/3)x20 -> 266.7/(1600-266.7)
    shifted = truth + [80 / 3, 0, 0, 0, 0]
    assert rect_iou(shifted, truth) == pytest.approx(0.2, abs=1e-4)
    assert not cornell_success(shifted, truth)
    assert cornell_success(truth + [20, 0, 0, 0, 0], truth)  # IoU 1/3


def test_suction_point_inner_half():
    face = np.array([0.0, 0.0, 0.10, 0.05, 0.0])
    pts = np.array([[0.024, 0.0], [0.026, 0.0], [0.0, 0.0124], [0.0, 0.013], [-0.02, -0.01]])
    np.testing.assert_array_equal(suction_point_success(pts, face), [True, False, True, False, True])
    turned = np.r_[face[:4], np.pi / 2]  # long side along world y
    np.testing.assert_array_equal(suction_point_success([[0.0, 0.024], [0.024, 0.0]], turned), [True, False])
    assert not suction_point_success([0.03, 0.0], face, inner_fraction=0.5)
    assert suction_point_success([0.03, 0.0], face, inner_fraction=0.8)


def test_quaternion_yaw_and_top_face():
    yaw = 0.7
    q = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    assert quat_to_yaw(q) == pytest.approx(yaw)
    face = world_top_face_rect(np.r_[0.1, 0.2, 0.015, q], np.array([0.1, 0.05, 0.03]))
    np.testing.assert_allclose(face, [0.1, 0.2, 0.1, 0.05, yaw])
