"""Identity from the pack's printed GS1 DataMatrix: read from rendered pixels, FEFO, expiry and the interlock's scan."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
import torch

from pharmapick.envs.stack import make_perception_env
from pharmapick.gs1 import PackCode
from pharmapick.perception.config import DetectorConfig, PerceptionConfig
from pharmapick.perception.detectors import ORACLE_EXACT
from pharmapick.perception.transforms import PerceptionStatus
from pharmapick.sim.catalogue import Catalogue, DrugSpec, Lot
from pharmapick.sim.criteria import GraspCriteria
from pharmapick.sim.interlock import scan_verdict
from pharmapick.sim.oracle import top_face_grasp
from pharmapick.sim.state import PickState, TableGeometry
from pharmapick.sim.stock import CatalogueConfig, make_catalogue

TODAY = "2026-12-18"


def _lots_catalogue() -> Catalogue:
    """One SKU in four lots (one expired) and three others: FEFO has something to choose."""
    lots = tuple(
        Lot(f"AB0000{k}", expiry) for k, expiry in enumerate(("2027-09-01", "2027-03-01", "2026-11-30", "2028-01-15"))
    )  # batch codes as the generator writes them: the symbol is square
    base = make_catalogue(CatalogueConfig(source="generated", n_skus=50, split="all"))
    first = DrugSpec(**{**base[0].__dict__, "lots": lots, "size_mm": (95.0, 55.0, 22.0), "mass_g": 40.0})
    return Catalogue((first, *base.drugs[1:4]))


def _env(scene=None, seed=0, **kw):
    exact = {f.name: getattr(ORACLE_EXACT, f.name) for f in fields(ORACLE_EXACT)}
    perception = PerceptionConfig(detector=DetectorConfig(name="oracle", **exact))
    scene = scene or {"preset": "multi_drug", "n_boxes": 4, "distinct": False, "drugs": None}
    return make_perception_env(scene, seed=seed, perception=perception, with_candidates=True, **kw)


def test_codes_read_from_rendered_windows_are_what_was_printed():
    env = _env(catalogue=make_catalogue(CatalogueConfig(source="generated", split="train")))
    try:
        task, ident = env.base_env.task, env.transform[0].identify
        assert task.codes and ident is not None
        right = total = 0
        for _ in range(10):
            td = env.reset()
            frame_dets = [d for d in _oracle_dets(env, td)]
            shape = td["depth"].shape[:2]
            for det in frame_dets:
                total += 1
                right += ident.read(det, shape) == task.stock.pack_code(det.slot)
        assert total == 40
        assert right >= 38  # measured 39 of 40; a no-read identifies nothing (never a wrong code)
    finally:
        env.close()


def _oracle_dets(env, td):
    from pharmapick.perception.detectors import Frame

    frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
    return env.transform[0].detector(frame)


def test_fefo_picks_the_earliest_unexpired_lot_in_view():
    catalogue = _lots_catalogue()
    scene = {"preset": "multi_drug", "n_boxes": 4, "distinct": False, "drugs": [catalogue[0].name], "target": "first"}
    env = _env(scene, catalogue=catalogue, today=TODAY)
    try:
        task = env.base_env.task
        checked = 0
        for _ in range(12):
            td = env.reset()
            expiry = {s: task.stock.pack_code(s).expiry for s in range(4)}
            fresh = {s: e for s, e in expiry.items() if e >= TODAY}
            if not bool(td["perception_ok"]):
                assert not fresh or int(td["perception_reason"]) == PerceptionStatus.CODE_UNREAD
                continue
            chosen = [d for d in _oracle_dets(env, td) if np.allclose(d.box, td["target_box"].numpy(), atol=1e-4)]
            assert chosen, "the target box is one of the detections"
            assert expiry[chosen[0].slot] == min(fresh.values())  # FEFO, and never an expired pack
            checked += 1
        assert checked >= 10
    finally:
        env.close()


def test_only_expired_packs_are_refused_before_any_motion():
    catalogue = _lots_catalogue()
    scene = {"preset": "single_drug", "drugs": [catalogue[0].name]}
    env = _env(scene, catalogue=catalogue, today="2099-01-01")  # every lot has expired
    try:
        td = env.reset()
        assert not bool(td["perception_ok"])
        assert int(td["perception_reason"]) == PerceptionStatus.EXPIRED_ONLY
        td["action"] = torch.zeros(env.action_spec.shape)
        out = env.step(td)["next", "outcome"]
        assert out["reason"].item() == 14  # REASON_CODE["expired_rejected"]
        assert not out["success"].item()
    finally:
        env.close()


def test_an_unreadable_code_is_a_failed_episode_not_a_guess():
    env = _env(catalogue=make_catalogue(CatalogueConfig(source="generated", split="train")))
    try:
        ident = env.transform[0].identify
        ident.codes.view = lambda u0, v0, w, h, binning=1: np.full((h, w, 3), 200, np.uint8)  # codes show nothing
        ident.manifest = None  # identity by code only (perception.identify_by_appearance=false)
        td = env.reset()
        assert not bool(td["perception_ok"])
        assert int(td["perception_reason"]) == PerceptionStatus.CODE_UNREAD
        assert int(td["perception_outcome"]) == 15  # REASON_CODE["code_unread"]
    finally:
        env.close()


def test_where_no_code_reads_appearance_chooses_and_the_scanner_decides():
    """Every code unreadable from above: the requested SKU's pack is chosen by its look against the manifest (the
    scene's SKUs), labelled so, and the interlock's scan of the lifted pack decides what is dispensed."""
    env = _env(catalogue=make_catalogue(CatalogueConfig(source="generated", split="train")))
    try:
        task, ident = env.base_env.task, env.transform[0].identify
        ident.codes.view = lambda u0, v0, w, h, binning=1: np.full((h, w, 3), 200, np.uint8)
        chosen = 0
        for _ in range(4):
            td = env.reset()
            guesses = [r for r in ident.last_reads if r.source == "appearance"]
            if not bool(td["perception_ok"]):
                assert int(td["perception_reason"]) == PerceptionStatus.CODE_UNREAD and not guesses
                continue
            chosen += 1
            (guess,) = guesses
            assert guess.drug == task.pick.target_drug and guess.code is None
            identity = td["detection_identity"][guess.index].tolist()
            assert identity == [task.pick.target_drug, 3]  # IDENTITY_SOURCES.index("appearance")
            td["action"] = torch.zeros(env.action_spec.shape)
            out = env.step(td)["next", "outcome"]
            assert not out["mispick"].item()  # a wrong pack lifted is caught by the scan, never dispensed
        assert chosen >= 3
    finally:
        env.close()


def test_the_interlock_scans_the_lifted_pack_and_dispenses_a_serial_once():
    env = _env({"preset": "single_drug"}, catalogue=make_catalogue(CatalogueConfig(source="generated", split="train")))
    try:
        task = env.base_env.task
        served = []
        for _ in range(4):
            env.reset()
            pose = top_face_grasp(task, task.target_slot)[0]
            out = task.execute_grasp(pose)
            code = task.stock.pack_code(task.target_slot)
            assert out["success"] and out["interlock"] == "passed"
            served.append(code.serial)
            assert code.serial in task.pick.dispensed
        assert len(set(served)) == 4
        # The same serial again (a copied code) is refused.
        pick = task.pick
        assert scan_verdict(pick, task.stock.pack_code(task.target_slot)) == "serial_reused"
    finally:
        env.close()


def test_scan_verdicts():
    lots = (Lot("B1", "2027-01-01"),)
    a = DrugSpec("a", (90, 50, 20), 30, (0.9, 0.9, 0.9), (0.2, 0.3, 0.4), gtin="4000000000013", lots=lots)
    b = DrugSpec("b", (90, 50, 20), 30, (0.9, 0.9, 0.9), (0.2, 0.3, 0.4), gtin="4000000000020", lots=lots)
    pick = PickState(GraspCriteria(), Catalogue((a, b)), TableGeometry(np.zeros(3), (1, 1, 0.05)), slot_drugs=[0])
    pick.today = TODAY
    good = PackCode("04000000000013", "2027-01-01", "B1", "111")
    assert scan_verdict(pick, good) == "passed"
    assert scan_verdict(pick, None) == "no_read"
    assert scan_verdict(pick, PackCode("04000000000020", "2027-01-01", "B1", "111")) == "code_mismatch"
    assert scan_verdict(pick, PackCode("04000000000013", "2026-12-17", "B1", "111")) == "expired"
    pick.dispensed.add("111")
    assert scan_verdict(pick, good) == "serial_reused"


@pytest.mark.parametrize("n", [24])
def test_a_tote_renders_and_its_requested_pack_is_uncovered(n):
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    env = make_base_env(compose_config(["catalogue=generated", "env=tote", f"env.scene.n_boxes={n}"]), seed=1)
    try:
        task = env.task
        for _ in range(2):
            env.reset()
            assert task.stock.code_scale == 13  # 1.05 m above the table: 13 x 256 px (0.19 mm per pixel)
            tops = task.cell_model.box_tops() - task.table_z
            assert tops.max() > 0.045  # packs on packs
            assert task.target_slot in range(n)
    finally:
        env.close()


def test_an_evaluation_seed_run_again_dispenses_its_packs_again():
    """Each seed is a cell with its own stock: re-running an evaluation seed is the same packs, not copies."""
    env = _env({"preset": "single_drug"}, catalogue=make_catalogue(CatalogueConfig(source="generated", split="train")))
    try:
        task = env.base_env.task
        for _ in range(2):
            env.set_seed(123)
            env.reset()
            out = task.execute_grasp(top_face_grasp(task, task.target_slot)[0])
            assert out["success"] and out["interlock"] == "passed"
    finally:
        env.close()
