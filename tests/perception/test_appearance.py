"""Identity by appearance: a pack's SKU from its label art and size against the tote's manifest (master data only)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pharmapick.perception.appearance import AppearanceMatcher, Reference, label_art_image
from pharmapick.perception.detectors import ORACLE_EXACT, Detection, Frame, OracleDetector
from pharmapick.sim.catalogue import Catalogue, DrugSpec
from pharmapick.sim.stock import CatalogueConfig, make_catalogue

F = 400.0  # focal length (px) of the synthetic camera, 1 m above the table
Z_TABLE = 1.0


def _drug(name, size, base, label, stripe=(0.1, 0.1, 0.1)) -> DrugSpec:
    return DrugSpec(name, size, 30.0, base, label, stripe)


CATALOGUE = Catalogue(
    (
        _drug("white_red", (100.0, 50.0, 20.0), (0.92, 0.92, 0.92), (0.80, 0.10, 0.10)),
        _drug("white_blue", (100.0, 50.0, 20.0), (0.92, 0.92, 0.92), (0.10, 0.20, 0.75)),
        _drug("green_small", (60.0, 30.0, 18.0), (0.20, 0.60, 0.30), (0.90, 0.90, 0.20)),
        _drug("white_red_big", (160.0, 90.0, 60.0), (0.92, 0.92, 0.92), (0.80, 0.10, 0.10)),
        _drug("not_in_tote", (90.0, 45.0, 20.0), (0.50, 0.30, 0.70), (0.20, 0.80, 0.80)),
    )
)


def _synthetic(packs, gain=(1.0, 1.0, 1.0), size=(256, 256)):
    """A top-down frame of flat packs ((catalogue index, cx px, cy px, angle deg), each its label art image warped
    in, lit by ``gain``), the table grey; with a segmentation and the packs' oracle detections."""
    H, W = size
    rgb = np.full((H, W, 3), 80, np.uint8)
    depth = np.full((H, W), Z_TABLE, np.float32)
    seg = np.zeros((H, W), np.int32)
    for slot, (k, cx, cy, ang) in enumerate(packs):
        drug = CATALOGUE[k]
        L, Wd, Hd = drug.size_mm
        z = Z_TABLE - Hd / 1000.0
        px_per_mm = F / (z * 1000.0)
        art = label_art_image(drug, px_per_mm=4.0)
        w_px, h_px = L * px_per_mm, Wd * px_per_mm
        src = np.float32([[0, 0], [art.shape[1], 0], [art.shape[1], art.shape[0]]])
        box = cv2.boxPoints(((cx, cy), (w_px, h_px), ang))  # bottom-left, top-left, top-right, bottom-right
        dst = np.float32([box[1], box[2], box[3]])
        M = cv2.getAffineTransform(src, dst)
        lit = np.clip(art.astype(np.float64) * np.asarray(gain), 0, 255).astype(np.uint8)
        warped = cv2.warpAffine(lit, M, (W, H), flags=cv2.INTER_LINEAR)
        inside = cv2.warpAffine(np.ones(art.shape[:2], np.uint8), M, (W, H), flags=cv2.INTER_NEAREST).astype(bool)
        rgb[inside] = warped[inside]
        depth[inside] = z
        seg[inside] = slot + 1
    K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]])
    frame = Frame(rgb=rgb, depth=depth, K=K, segmentation=seg, box_drug=np.array([p[0] for p in packs]))
    return frame, OracleDetector(error=ORACLE_EXACT)(frame)


def test_references_come_from_the_master_data_label_art():
    ref = Reference.from_drug(0, CATALOGUE[0])
    assert ref.size_m == pytest.approx((0.10, 0.05, 0.02))
    np.testing.assert_allclose(ref.palette[:3], [CATALOGUE[0].color, CATALOGUE[0].label_color, (0.1, 0.1, 0.1)])
    # the label panel is 80% x 70% of the face, less the stripe and the code on it; the stripe ~6%, the code ~5%
    base, label, stripe, code = ref.shares
    assert 0.45 < label < 0.56 and 0.04 < stripe < 0.08 and 0.03 < code < 0.08
    assert base + label + stripe + code == pytest.approx(1.0)
    art = label_art_image(CATALOGUE[0], px_per_mm=2.0)
    assert art.shape == (100, 200, 3) and tuple(art[50, 100]) == (204, 26, 26)  # the label's red at the centre


def test_a_bad_manifest_or_request_is_one_line():
    with pytest.raises(ValueError, match="manifest is empty"):
        AppearanceMatcher(CATALOGUE, [])
    with pytest.raises(ValueError, match="not in the catalogue"):
        AppearanceMatcher(CATALOGUE, [0, 9])
    frame, dets = _synthetic([(0, 60, 60, 0.0)])
    with pytest.raises(ValueError, match="not in the manifest"):
        AppearanceMatcher(CATALOGUE, [0, 1]).rank(frame, dets, 4)


@pytest.mark.parametrize("gain", [(1.0, 1.0, 1.0), (1.15, 1.0, 0.75), (0.7, 0.72, 0.8)])
def test_synthetic_packs_are_told_apart_under_a_coloured_light(gain):
    # same size, other label; other size, same art; a small green pack: 4 SKUs, 6 packs, warm / dim light
    packs = [(0, 60, 50, 10.0), (1, 180, 60, -30.0), (2, 70, 180, 80.0), (3, 180, 180, 0.0), (0, 120, 115, 95.0)]
    frame, dets = _synthetic(packs, gain)
    matcher = AppearanceMatcher(CATALOGUE, [0, 1, 2, 3])
    est = matcher.illuminant(frame, dets)
    np.testing.assert_allclose(est / est[1], np.asarray(gain) / gain[1], atol=0.06)  # the light's colour
    for det in dets:
        sku, margin = matcher.match(frame, det, frame.segmentation == det.slot + 1)
        assert sku == packs[det.slot][0] and margin >= matcher.accept_margin
    # rank: the packs of white_red first, both accepted; the others below the acceptance margin
    ranked = matcher.rank(frame, dets, 0)
    first = {dets[i].slot for i, _ in ranked[:2]}
    assert first == {0, 4}
    assert all(matcher.accepted(0, i, s) for i, s in ranked[:2])
    assert not any(matcher.accepted(0, i, s) for i, s in ranked[2:])


def test_packs_whose_code_read_anchor_the_light():
    packs = [(0, 60, 50, 10.0), (1, 180, 60, -30.0), (2, 70, 180, 80.0), (3, 180, 180, 0.0)]
    gain = (1.2, 0.95, 0.7)
    frame, dets = _synthetic(packs, gain)
    matcher = AppearanceMatcher(CATALOGUE, [0, 1, 2, 3])
    est = matcher.illuminant(frame, dets, known={0: 0, 1: 1})  # detection index -> SKU its code read as
    np.testing.assert_allclose(est / est[1], np.asarray(gain) / gain[1], atol=0.06)
    assert [matcher.match(frame, d, frame.segmentation == d.slot + 1)[0] for d in dets[2:]] == [2, 3]


def test_a_face_that_shows_only_what_two_skus_share_is_no_guess():
    # white_red and white_blue differ only in the label: with the label covered, the white border alone is no guess
    frame, dets = _synthetic([(0, 128, 128, 0.0), (1, 60, 60, 0.0), (1, 200, 200, 20.0)])
    matcher = AppearanceMatcher(CATALOGUE, [0, 1, 2])
    matcher.illuminant(frame, dets)
    det = next(d for d in dets if d.slot == 0)
    mask = frame.segmentation == 1
    border = mask.copy()
    border[119:138, 110:146] = False  # the label panel (and most of the code) hidden
    sku, margin = matcher.match(frame, det, border)
    assert sku is None and margin < matcher.accept_margin


def test_the_size_tells_packs_of_the_same_art_apart():
    frame, dets = _synthetic([(3, 128, 128, 0.0), (0, 50, 50, 0.0)])
    matcher = AppearanceMatcher(CATALOGUE, [0, 3])
    matcher.illuminant(frame, dets)
    for det in dets:
        sku, _ = matcher.match(frame, det, frame.segmentation == det.slot + 1)
        assert sku == (3, 0)[det.slot]


@pytest.fixture(scope="module")
def tote_frames():
    """Rendered frames of a small tote (8 packs of 4 train SKUs) under standard randomization, with the truth."""
    import yaml

    from pharmapick.envs.pick_env import make_env
    from pharmapick.sim.randomization import RandomizationConfig

    with open("conf/randomization/standard.yaml") as f:
        standard = RandomizationConfig.from_any(yaml.safe_load(f))
    catalogue = make_catalogue(CatalogueConfig(source="generated", split="train"))
    env = make_env(
        "tote", seed=11, n_boxes=8, skus_per_tote=4, camera_above_table=1.05, catalogue=catalogue,
        randomization=standard,
    )  # fmt: skip
    out = []
    try:
        for _ in range(3):
            td = env.reset()
            frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
            state = env.task.box_state()
            out.append((frame, state))
    finally:
        env.close()
    return catalogue, out


def test_rendered_tote_packs_with_their_whole_face_seen_are_told_right(tote_frames):
    catalogue, frames = tote_frames
    right = accepted = wrong = total = 0
    for frame, _ in frames:
        drugs = np.asarray(frame.box_drug)
        matcher = AppearanceMatcher(catalogue, sorted(set(drugs.tolist())))
        dets = OracleDetector(error=ORACLE_EXACT)(frame)
        truth = Frame(frame.rgb, frame.depth, frame.K, frame.T_world_cam, frame.table_height)  # no simulator state
        masks = [frame.segmentation == d.slot + 1 for d in dets]
        matcher.illuminant(truth, dets, masks)
        for det, mask in zip(dets, masks, strict=True):
            if _covered(frame, det.slot):
                continue
            m = matcher.explain(truth, det, mask)
            total += 1
            right += m.sku == int(drugs[det.slot])
            accepted += m.accepted
            wrong += m.accepted and m.sku != int(drugs[det.slot])
    # measured (2026-12-24): 20 unoccluded packs, 20 right, 20 accepted
    assert total >= 12
    assert wrong == 0
    assert right == total and accepted >= total - 2


def _covered(frame, slot) -> bool:
    """Whether another pack hides part of the slot's face (its pixels border another pack's nearer ones)."""
    seg = frame.segmentation
    mine = (seg == slot + 1).astype(np.uint8)
    ring = cv2.dilate(mine, np.ones((3, 3), np.uint8)).astype(bool) & ~mine.astype(bool)
    others = ring & (seg > 0) & (seg != slot + 1)
    z_me = np.median(frame.depth[mine.astype(bool)])
    return bool((frame.depth[others] < z_me - 0.002).any()) or mine.sum() < 40


def test_rank_puts_the_requested_skus_packs_first(tote_frames):
    catalogue, frames = tote_frames
    requests = first_accepted = guesses = 0
    for frame, _ in frames:
        drugs = np.asarray(frame.box_drug)
        matcher = AppearanceMatcher(catalogue, sorted(set(drugs.tolist())))
        dets = OracleDetector(error=ORACLE_EXACT)(frame)
        bare = Frame(frame.rgb, frame.depth, frame.K, frame.T_world_cam, frame.table_height)
        masks = [frame.segmentation == d.slot + 1 for d in dets]
        for sku in matcher.manifest.tolist():
            ranked = matcher.rank(bare, dets, sku, masks)
            assert len(ranked) == len(dets) and [s for _, s in ranked] == sorted((s for _, s in ranked), reverse=True)
            requests += 1
            first_accepted += matcher.accepted(sku, *ranked[0])
            for i, score in ranked:  # an accepted guess is always a pack of the SKU
                if matcher.accepted(sku, i, score):
                    guesses += 1
                    assert int(drugs[dets[i].slot]) == sku
    assert first_accepted >= requests - 1 and guesses >= 20  # measured (2026-12-24): 11 of 11; 24 of 24 packs


def test_the_appearance_bench_reports_its_figures(capsys):
    import json

    from pharmapick.bench.__main__ import main

    assert main(["appearance", "--json", "--scene", "multi_drug", "--episodes", "2"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["packs"] == 8 and out["accepted_wrong"] == 0 and out["top1"] >= 0.75
    assert set(out["by_visible"]) == {"0.0-0.5", "0.5-0.95", "0.95-inf"} and out["match_ms"] > 0


def test_a_detection_without_a_mask_uses_its_box():
    frame, dets = _synthetic([(2, 100, 100, 30.0), (1, 190, 190, 0.0)])
    matcher = AppearanceMatcher(CATALOGUE, [0, 1, 2])
    plain = [Detection(d.cx, d.cy, d.w * 0.9, d.h * 0.9, d.theta) for d in dets]  # no slot, no mask
    matcher.illuminant(frame, plain)
    assert [matcher.match(frame, d)[0] for d in plain] == [2, 1]
