"""Boundary candidates on a rotated rectangle: on the perimeter, 10 +- 1 px apart, clockwise, all sides."""

import numpy as np
import pytest

from pharmapick.perception.grasp_metrics import angle_difference

from ._scenes import TABLE_DEPTH, cut, distance_to_rect_sides, draw_rects, rect_corners

RECT = (128.4, 120.7, 90.0, 44.0, np.deg2rad(28))
HEIGHT = 0.03


@pytest.fixture(scope="module")
def cands():
    scene = draw_rects([RECT], [HEIGHT])
    return cut(scene["rgb"], scene["depth"], np.array(RECT), table_depth=TABLE_DEPTH)


def sides(points):
    d = distance_to_rect_sides(points, RECT)
    return d.min(axis=1), d.argmin(axis=1)


def test_shapes_and_dtypes(cands):
    k = len(cands)
    assert 24 <= k <= 28  # perimeter 268 px / 10 px
    assert cands.reason == ""
    assert cands.crops.shape == (k, 4, 64, 64) and cands.crops.dtype == np.float32
    assert cands.boxes.shape == (k, 5) and cands.points.shape == (k, 2)
    assert 0.0 <= cands.crops[:, :3].min() and cands.crops[:, :3].max() <= 1.0


def test_points_on_perimeter_and_all_sides(cands):
    dist, side = sides(cands.points)
    assert dist.max() < 1.5
    counts = np.bincount(side, minlength=4)
    assert (counts >= 3).all(), counts


def test_spacing_along_the_boundary(cands):
    gaps = np.linalg.norm(np.diff(cands.points, axis=0), axis=1)
    _, side = sides(cands.points)
    same_side = side[1:] == side[:-1]
    assert same_side.mean() > 0.7
    assert np.all(np.abs(gaps[same_side] - 10.0) <= 1.0), gaps[same_side]


def test_clockwise_from_top_left(cands):
    p = cands.points.astype(np.float64)
    shoelace = np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    assert shoelace > 0  # positive in y-down image coordinates = clockwise on screen
    top = rect_corners(RECT)[np.argmin(rect_corners(RECT)[:, 1])]
    assert np.linalg.norm(p[0] - top) < 1.5


def test_angles_are_inward_normals(cands):
    _, side = sides(cands.points)
    c = rect_corners(RECT)
    centre = np.array(RECT[:2])
    for i in range(1, len(side) - 1):
        if not (side[i - 1] == side[i] == side[i + 1]):
            continue  # next to a corner the fitted line is bent by design
        a, b = c[side[i]], c[(side[i] + 1) % 4]
        edge = np.arctan2(b[1] - a[1], b[0] - a[0])
        assert np.rad2deg(angle_difference(cands.boxes[i, 4], edge + np.pi / 2)) < 3.0
        n = np.array([np.cos(cands.boxes[i, 4]), np.sin(cands.boxes[i, 4])])
        assert n @ (centre - cands.points[i]) > 0


def test_eq2_size_and_offset(cands):
    side = 0.75 * 90.0
    np.testing.assert_allclose(cands.boxes[:, 2:4], side, rtol=1e-6)
    n = np.column_stack([np.cos(cands.boxes[:, 4]), np.sin(cands.boxes[:, 4])])
    offset = np.sum((cands.boxes[:, :2] - cands.points) * n, axis=1)
    np.testing.assert_allclose(offset, side * (0.5 - 0.125), atol=1e-3)


def test_crop_depth_channel_shows_boundary(cands):
    _, side = sides(cands.points)
    i = next(i for i in range(1, len(side) - 1) if side[i - 1] == side[i] == side[i + 1])
    depth = cands.crops[i, 3]
    assert depth[32, 2] == pytest.approx(0.0, abs=1e-6)  # background strip left of the boundary
    assert depth[32, 40] == pytest.approx(HEIGHT, abs=1e-5)  # inside the box
    assert cands.crops[i, :3, 32, 40] * 255 == pytest.approx([220, 40, 40], abs=1.0)


def test_max_candidates_keeps_all_sides():
    scene = draw_rects([RECT], [HEIGHT])
    c = cut(scene["rgb"], scene["depth"], RECT, table_depth=TABLE_DEPTH, max_candidates=12)
    assert len(c) == 12
    assert len(np.unique(sides(c.points)[1])) == 4


def test_estimated_table_matches_given():
    scene = draw_rects([RECT], [HEIGHT])
    a = cut(scene["rgb"], scene["depth"], RECT)
    b = cut(scene["rgb"], scene["depth"], RECT, table_depth=TABLE_DEPTH)
    np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-4)


@pytest.mark.parametrize(
    ("depth_value", "rect", "reason"),
    [
        (0.0, RECT, "depth"),
        (np.nan, RECT, "depth"),
        (None, (400.0, 400.0, 40.0, 20.0, 0.0), "outside"),
        (None, (128.0, 128.0, 0.0, 20.0, 0.0), "degenerate"),
        ("flat", RECT, "boundary"),
    ],
)
def test_bad_input_gives_zero_candidates_and_a_reason(depth_value, rect, reason):
    scene = draw_rects([RECT], [HEIGHT])
    depth = scene["depth"]
    if depth_value == "flat":
        depth = np.full_like(depth, TABLE_DEPTH)
    elif depth_value is not None:
        depth = np.full_like(depth, depth_value)
    c = cut(scene["rgb"], depth, np.array(rect))
    assert len(c) == 0 and reason in c.reason
    assert c.crops.shape == (0, 4, 64, 64)


def test_empty_image():
    c = cut(np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0, 1), np.float32), RECT)
    assert len(c) == 0 and "depth" in c.reason


def test_box_context_is_the_action_that_reaches_the_detected_centre():
    """(dx, dy) fed to the networks are exactly the (nx, ny) that land on the detection's centre; (ex, ey) its half
    extents along the candidate's axes, in the same units."""
    from pharmapick.perception.action_mapping import action_to_pixel
    from pharmapick.perception.regions import box_context

    detection = np.array([100.0, 60.0, 80.0, 40.0, 0.3])
    boxes = np.array([[100.0, 60.0, 40.0, 40.0, 0.3], [90.0, 70.0, 50.0, 50.0, -1.1], [130.0, 40.0, 20.0, 20.0, 2.0]])
    ctx = box_context(detection, boxes)
    np.testing.assert_allclose(ctx[0], [0.0, 0.0, 2.0, 1.0], atol=1e-6)  # same frame: half extents 40/20, 20/20
    for box, (dx, dy, _, _) in zip(boxes, ctx, strict=True):
        np.testing.assert_allclose(action_to_pixel(np.array([dx, dy]), box), detection[:2], atol=1e-4)
    # Rotated by 90 degrees relative to the detection: the extents swap.
    rotated = box_context(detection, np.array([[100.0, 60.0, 40.0, 40.0, 0.3 + np.pi / 2]]))
    np.testing.assert_allclose(rotated[0, 2:], [1.0, 2.0], atol=1e-6)


def test_box_channels_are_constant_planes_after_the_image_channels():
    rgb = np.full((96, 96, 3), 40, np.uint8)
    depth = np.full((96, 96), 1.0, np.float32)
    depth[30:66, 20:76] = 0.97
    box = np.array([47.5, 47.5, 56, 36, 0.0])
    plain = cut(rgb, depth, box, crop_size=32, table_depth=1.0)
    ctx = cut(rgb, depth, box, crop_size=32, table_depth=1.0, box_channels=True)
    assert ctx.crops.shape == (len(plain), 8, 32, 32)
    np.testing.assert_array_equal(ctx.crops[:, :4], plain.crops)
    planes = ctx.crops[:, 4:]
    np.testing.assert_array_equal(planes, np.broadcast_to(planes[:, :, :1, :1], planes.shape))
    assert np.abs(planes[:, 0, 0, 0]).max() < 1.0  # every candidate reaches the centre of this box
