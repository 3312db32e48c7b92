"""Identity by codes in one pass over the view (a dense tote), the kept view, and the scan tunnel's tilted cameras."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from pharmapick.perception.codes import CodeIdentifier, CodeRead
from pharmapick.perception.detectors import ORACLE_EXACT, Frame, OracleDetector


@pytest.fixture(scope="module")
def tote():
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    overrides = ["env=tote", "catalogue=generated", "catalogue.split=heldout", "detector=oracle"]
    cfg = compose_config([*overrides, "env.scene.n_boxes=24"])
    env = make_perception_env(seed=1, perception=cfg.perception, base_env=make_base_env(cfg, 1))
    td = env.reset()
    frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
    yield env, frame, OracleDetector(error=ORACLE_EXACT)(frame)
    env.close()


def test_one_pass_reads_the_tote_as_reading_each_pack_alone(tote):
    env, frame, dets = tote
    task, ident = env.base_env.task, env.transform[0].identify.codes
    ident.last_view = None
    reads = ident.read_view(frame, dets)
    windows = ident.last_view.windows
    assert [r.index for r in reads] == list(range(len(dets)))
    new = old = 0
    ident.last_windows = 0
    for det, read in zip(dets, reads, strict=True):
        truth = task.stock.pack_code(det.slot)
        alone = ident.read(det, frame.depth.shape, frame.segmentation == det.slot + 1)
        assert read.code in (None, truth) and alone in (None, truth)  # never another pack's code
        new += read.code == truth
        old += alone == truth
        if read.code is not None:
            assert read.source == "code" and read.drug == task.pick.slot_drugs[det.slot]
            assert read.sku == task.pick.catalogue[read.drug].name
        else:
            assert (read.source, read.drug, read.sku) == (None, None, None)
    print(f"one pass: {new} read, {windows} windows; each pack alone: {old} read, {ident.last_windows} windows")
    # measured (seed 1, 24 packs): one pass 18 read with 39 windows; each pack alone 18 with 66
    assert new >= old - 1 and new >= 14
    assert windows < 0.7 * ident.last_windows


def test_a_second_request_on_the_same_view_reads_nothing_new(tote):
    env, frame, dets = tote
    ident = env.transform[0].identify.codes
    ident.last_view = None
    drug = env.base_env.task.pick.target_drug
    first = ident(frame, dets, drug)
    assert ident.last_windows > 0
    reads = list(ident.last_reads)
    assert len(reads) == len(dets) and all(isinstance(r, CodeRead) for r in reads)
    again = ident(frame, dets, drug)
    assert ident.last_windows == 0  # the kept view: nothing located or decoded again
    assert again[1] == first[1] and again[0] is first[0]
    assert [r.code for r in ident.last_reads] == [r.code for r in reads]


def test_a_changed_region_alone_is_read_again(tote):
    env, frame, dets = tote
    ident = env.transform[0].identify.codes
    ident.last_view = None
    ident.read_view(frame, dets)
    view = ident.last_view
    done = [s for s in view.spots if s.decoded and s.codes]
    assert len(done) >= 5
    gone = done[0]  # a pack leaves: its region of the picture and depth changes
    rgb, depth = frame.rgb.copy(), frame.depth.copy()
    u, v = int(gone.u), int(gone.v)
    rgb[v - 6 : v + 7, u - 6 : u + 7] = 90
    depth[v - 6 : v + 7, u - 6 : u + 7] += 0.02
    later = Frame(rgb, depth, frame.K, frame.T_world_cam, frame.table_height, frame.segmentation, frame.box_drug)
    ident.last_windows = 0
    ident.read_view(later, dets)
    kept = ident.last_view.spots
    assert ident.last_view is not view
    assert all(any(k is s for k in kept) for s in done[1:] if max(abs(s.u - u), abs(s.v - v)) > 20)
    assert not any(k is gone for k in kept)
    # only spots in the changed region were decoded again (a few windows, not the view's)
    assert ident.last_windows <= 4 < view.windows


def test_a_pack_read_alone_has_its_whole_window_read_once_a_scene(tote, monkeypatch):
    """The next picture of the same tote detects an unmoved pack a little differently (the sensor's noise): it is
    read alone again (its located spots may decode under the new noise), but its whole window, the costly part, only
    where the picture changed around it."""
    from dataclasses import replace

    env, frame, dets = tote
    ident = env.transform[0].identify.codes
    ident.last_view = None
    calls = []
    real = CodeIdentifier._read_alone

    def counted(self, det, shape, face, whole):
        calls.append((det, whole))
        return real(self, det, shape, face, whole)

    monkeypatch.setattr(CodeIdentifier, "_read_alone", counted)
    ident.read_view(frame, dets)
    first = [det for det, whole in calls if whole]
    assert first and len(first) == len(calls)  # the first picture: every pack read alone reads its whole window
    moved = first[0]
    jittered = [replace(d, cx=d.cx + 0.6, cy=d.cy - 0.5, w=d.w + 0.8) for d in dets]
    rgb, depth = frame.rgb.copy(), frame.depth.copy()
    u, v = int(moved.cx), int(moved.cy)
    rgb[v - 3 : v + 4, u - 3 : u + 4] = 90  # the picture changes at one of them only
    depth[v - 3 : v + 4, u - 3 : u + 4] += 0.02
    later = Frame(rgb, depth, frame.K, frame.T_world_cam, frame.table_height, frame.segmentation, frame.box_drug)
    calls.clear()
    ident.read_view(later, jittered)
    at = (round(moved.cx, 3), round(moved.cy, 3))
    again = {(round(det.cx - 0.6, 3), round(det.cy + 0.5, 3)): w for det, w in calls}
    others = {k: w for k, w in again.items() if k != at}
    assert others and not any(others.values())  # those whose code did not read: read alone again, no whole window
    assert again.get(at, True)  # where the picture changed: all of it


def test_spots_are_located_on_the_picture_without_rendering(tote):
    env, frame, dets = tote
    calls = []
    ident = CodeIdentifier(lambda *a: calls.append(a) or np.zeros((8, 8, 3), np.uint8), 13, env.base_env.catalogue, "")
    view = ident.view_reads(frame)
    assert calls == [] and len(view.spots) >= 15  # locating renders nothing; ~1 spot per visible code and a few more


def _tilt(task, slot: int, degrees: float) -> None:
    m, d = task.cell_model.m, task.cell_model.d
    body = task.pick.box_body[slot]
    adr = m.jnt_qposadr[m.body_jntadr[body]]
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([1.0, 0.3, 0.0]) / np.hypot(1.0, 0.3), np.deg2rad(degrees))
    d.qpos[adr + 3 : adr + 7] = quat
    mujoco.mj_forward(m, d)


def test_the_scan_tunnel_reads_a_tilted_pack(monkeypatch):
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.sim.cell import stock as stock_module
    from pharmapick.sim.stock import CatalogueConfig, make_catalogue

    env = make_perception_env({"preset": "single_drug"}, catalogue=make_catalogue(CatalogueConfig(source="generated")))
    try:
        env.reset()
        task = env.base_env.task
        slot = task.target_slot
        truth = task.stock.pack_code(slot)
        assert task.stock.scan_held(slot) == truth and task.stock.last_scan_cameras == 1  # level: the camera below
        _tilt(task, slot, 70.0)
        assert task.stock.scan_held(slot) == truth  # leaning 70 degrees: a tilted camera of the tunnel reads it
        assert task.stock.last_scan_cameras >= 1
        monkeypatch.setattr(stock_module, "SCANNER_TILTS_DEG", (0.0,))  # the camera below alone does not
        assert task.stock.scan_held(slot) is None
    finally:
        env.close()


def test_a_code_seen_edge_on_does_not_show():
    """FEFO's judge: a pack standing on its side shows its code edge-on to the camera above (nothing reads it)."""
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.sim.stock import CatalogueConfig, make_catalogue

    env = make_perception_env({"preset": "single_drug"}, catalogue=make_catalogue(CatalogueConfig(source="generated")))
    try:
        env.reset()
        task = env.base_env.task
        slot = task.target_slot
        assert slot in task.sensing.pickable_slots() and task.sensing.code_shows(slot)
        _tilt(task, slot, 88.0)
        assert not task.sensing.code_shows(slot)
    finally:
        env.close()
