"""What lies on what, from the detections' whole faces, visible masks and depth (pharmapick.perception.stacking)."""

from dataclasses import dataclass

import numpy as np
import pytest

from pharmapick.perception.detectors import Detection
from pharmapick.perception.stacking import MIN_COVER_PX, lying_on, true_lying_on


@dataclass(frozen=True)
class _Seen(Detection):
    """A detection with a given visible mask."""

    mask: np.ndarray | None = None

    def visible_mask(self, height: int, width: int) -> np.ndarray:
        return self.mask


def _box(shape, u0, v0, u1, v1) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[v0:v1, u0:u1] = True
    return m


def test_a_pack_across_another_lies_on_it_and_hides_its_share():
    """A 60 x 30 px pack at 20 mm, a 20 x 40 px one across its middle at 45 mm: the second lies on the first."""
    shape = (128, 128)
    low, high = _box(shape, 30, 50, 90, 80), _box(shape, 50, 45, 70, 85)
    height = np.zeros(shape)
    height[low] = 0.020
    height[high] = 0.045
    a = _Seen(60, 65, 60, 30, 0.0, mask=low & ~high)  # whole face 60 x 30 centred at (60, 65)
    b = _Seen(60, 65, 40, 20, np.pi / 2, mask=high)
    covers = lying_on([a, b], height)
    assert covers[0].on == (1,) and covers[1].on == ()
    assert covers[0].hidden_share == pytest.approx(20 * 30 / (60 * 30), abs=0.05)
    assert covers[1].hidden_share < 0.1  # its box edge: fillPoly takes the boundary pixels in
    # at the same height the neighbour is beside it, not on it
    flat = np.where(low | high, 0.020, 0.0)
    assert lying_on([a, b], flat)[0].on == ()
    # a detection without a visible mask: nothing known to lie on it
    assert lying_on([Detection(60, 65, 60, 30, 0.0), b], height)[0].on == ()


def test_true_lying_on_reads_the_labels():
    shape = (64, 64)
    visible = np.zeros(shape, np.uint8)
    visible[10:30, 10:20] = 1  # slot 0 seen in part
    visible[10:30, 20:30] = 2  # slot 1 seen over slot 0's right half
    faces = [_box(shape, 10, 10, 30, 30), _box(shape, 20, 10, 30, 30)]
    assert true_lying_on(visible, faces) == {(1, 0)}
    assert true_lying_on(visible, faces, min_px=201) == set()
    assert MIN_COVER_PX < 200
