"""Whether the cup takes a visible face, from its mask and the depth, and the FEFO choice that uses it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from pharmapick.gs1 import PackCode
from pharmapick.perception.codes import CodeIdentifier, CodeRead
from pharmapick.perception.detectors import Detection, Frame
from pharmapick.perception.graspability import CUP_REACH_M, SEAL_LEAN_DEG, grade_face
from pharmapick.sim.stock import CatalogueConfig, make_catalogue

F, C, SHAPE = 400.0, 64.0, (128, 128)
K = np.array([[F, 0.0, C], [0.0, F, C], [0.0, 0.0, 1.0]])
T = np.eye(4)
T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 1 m: camera x = world x, y = -world y
T[2, 3] = 1.0


@dataclass(frozen=True)
class _Seen(Detection):
    mask: np.ndarray | None = None

    def visible_mask(self, height: int, width: int) -> np.ndarray:
        return self.mask


def _face(u0, v0, u1, v1) -> np.ndarray:
    m = np.zeros(SHAPE, bool)
    m[v0:v1, u0:u1] = True
    return m


def _plane_depth(height_m: float, lean_deg: float) -> np.ndarray:
    """Z-depth of the plane z = height + tan(lean) * y (world), seen by the camera above."""
    v = np.arange(SHAPE[0], dtype=np.float64)[:, None] * np.ones(SHAPE[1])
    t = np.tan(np.deg2rad(lean_deg))
    return ((1.0 - height_m) / (1.0 - t * (v - C) / F)).astype(np.float32)


@pytest.mark.parametrize("lean", [0.0, 12.0, 20.0, 35.0])
def test_the_face_plane_lean_is_measured_and_past_the_seal_takes_no_cup(lean):
    face = _face(40, 40, 90, 80)  # 50 x 40 px at ~0.97 m: ~120 x 100 mm
    grade = grade_face(face, _plane_depth(0.03, lean), K, T)
    assert grade.lean_deg == pytest.approx(lean, abs=0.5)
    assert grade.takes_cup == (lean <= SEAL_LEAN_DEG)
    assert grade.reach_m == pytest.approx(20 * 0.97 / F, rel=0.1)


def test_a_sliver_of_a_face_takes_no_cup_and_nothing_known_takes_it():
    depth = _plane_depth(0.03, 0.0)
    sliver = _face(40, 40, 90, 42)  # 2 px (~5 mm) wide: its middle ~2.4 mm from an edge, under the pads' 7 mm
    grade = grade_face(sliver, depth, K, T)
    assert grade.reach_m < CUP_REACH_M and not grade.takes_cup
    assert grade_face(None, depth, K, T).takes_cup  # no mask: perception cannot say
    assert grade.order > grade_face(_face(40, 40, 90, 80), depth, K, T).order


def _chooser(monkeypatch, expiries: list[str]):
    """A code reader whose reads are given: every detection reads as SKU 0 with the given expiries."""
    catalogue = make_catalogue(CatalogueConfig(source="generated"))
    ident = CodeIdentifier(lambda *a: np.zeros((8, 8, 3), np.uint8), 13, catalogue, "2026-12-24")
    gtin = catalogue[0].gtin.zfill(14)
    reads = [
        CodeRead(i, PackCode(gtin, e, f"B{i}", f"S{i}"), 0, catalogue[0].name, "code") for i, e in enumerate(expiries)
    ]
    monkeypatch.setattr(CodeIdentifier, "read_view", lambda self, *a, **k: reads)
    monkeypatch.setattr(CodeIdentifier, "_plausible", lambda self, *a: True)
    return ident


def test_within_a_lot_the_level_face_is_chosen_and_fefo_decides_between_lots(monkeypatch):
    left, right = _face(10, 40, 50, 80), _face(70, 40, 110, 80)
    dets = [_Seen(30, 60, 40, 40, 0.0, mask=left), _Seen(90, 60, 40, 40, 0.0, mask=right)]

    def frame(left_lean: float) -> Frame:
        depth = np.where(left, _plane_depth(0.03, left_lean), _plane_depth(0.03, 0.0)).astype(np.float32)
        rgb = np.zeros((*SHAPE, 3), np.uint8)
        return Frame(rgb, depth, K, T, 0.0)

    same = _chooser(monkeypatch, ["2027-06-30", "2027-06-30"])
    same.graspable_first = True
    assert same(frame(0.0), dets, 0)[0] is dets[0]  # two level faces: the first detected
    assert same(frame(18.0), dets, 0)[0] is dets[1]  # the same lot: the level one
    assert same(frame(40.0), dets, 0)[0] is dets[1]  # ... and not one past the seal
    same.graspable_first = False
    assert same(frame(18.0), dets, 0)[0] is dets[0]  # off: detection order
    earlier = _chooser(monkeypatch, ["2027-03-31", "2027-06-30"])
    earlier.graspable_first = True
    assert earlier(frame(40.0), dets, 0)[0] is dets[0]  # FEFO between lots, whatever the face
