"""GraspPlanner on coded stock: the pack chosen by its printed code (FEFO), as the env's own perception chooses it."""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from deploy_helpers import coded_pack, plan_args


def _table(f) -> float:
    return float(f["table_height"][0])


def _same_pose(plan_pose, f) -> None:
    """The planned pose is the episode's grasp pose, once clipped to the env's action box as its mapping clips it."""
    low, high = f["bounds"]
    np.testing.assert_allclose(np.clip(plan_pose, low, high), f["grasp_pose"], atol=1e-5)


def test_coded_plan_is_what_the_env_perceives_and_the_evaluation_policy_executes(coded_planner, coded_frames):
    """On rendered tote frames the planner reads the codes the env's perception read (the same windows: exactly the
    same reads), chooses the same pack and the same candidate, and its best grasp is the episode's grasp pose; from
    the whole sensor image (tiled from the same cell; its noise drawn per tile) it chooses the same pack and
    candidate too."""
    ok = 0
    for f in coded_frames:
        assert f["reason"] == 0  # every frame here perceives: the tote's codes read
        for kw in (dict(view=f["windows"], scale=f["scale"]), dict(hires=f["hires"])):
            plan = coded_planner.plan(*plan_args(f), table_height=_table(f), manifest=f["manifest"], **kw)
            assert plan.reason == "ok", plan.reason
            np.testing.assert_allclose(plan.detection["box"], f["target_box"], atol=1e-4)
            assert plan.best.candidate == plan.policy_candidate == f["candidate_index"]
            _same_pose(plan.best.pose, f)
            if "view" in kw:
                assert [(r["detection"], r["code"]) for r in plan.codes] == [
                    (i, None if c is None else c.__dict__) for i, c in f["reads"]
                ]
            # FEFO: the chosen pack is the earliest unexpired read of the requested GTIN
            gtin = plan.code["gtin"]
            fresh = [
                r["code"]["expiry"] for r in plan.codes if r["code"] and r["code"]["gtin"] == gtin and not r["expired"]
            ]
            assert plan.code["expiry"] == min(fresh) and plan.today == f["manifest"]["today"]
            assert plan.drug == f["name"] and coded_planner.catalogue[f["drug"]].gtin.zfill(14) == gtin
        ok += 1
    assert ok == len(coded_frames) == 6
    # the drug by GTIN, and without a manifest (the policy's catalogue the GTIN table), the same plan
    f = coded_frames[0]
    gtin = coded_planner.catalogue[f["drug"]].gtin
    a = coded_planner.plan(*plan_args(f)[:4], gtin, hires=f["hires"], manifest=f["manifest"])
    b = coded_planner.plan(*plan_args(f)[:4], f["name"], hires=f["hires"], today=f["manifest"]["today"])
    assert a.best == b.best and a.code == b.code and json.loads(json.dumps(a.to_dict()))["code"] == a.code


def test_coded_reasons_code_unread_and_expired_only(coded_planner, coded_frames):
    f = coded_frames[1]
    args = plan_args(f)
    later = coded_planner.plan(*args, hires=f["hires"], manifest=f["manifest"], today="2099-01-01")
    assert later.reason == "expired_only" and later.grasps == [] and later.code is None and later.detection is None
    assert all(r["expired"] for r in later.codes if r["code"])
    by_code = coded_planner.perception
    coded_planner.perception = replace(by_code, identify_by_appearance=False)
    try:
        black = coded_planner.plan(*args, hires=np.zeros_like(f["hires"]), manifest=f["manifest"])
    finally:
        coded_planner.perception = by_code
    assert black.reason == "code_unread" and black.grasps == [] and all(r["code"] is None for r in black.codes)
    # by appearance (the default): where no code reads, the SKU's look against the manifest chooses the pack
    look = coded_planner.plan(*args, hires=np.zeros_like(f["hires"]), manifest=f["manifest"])
    guesses = [r for r in look.codes if r["identity"] == "appearance"]
    assert look.reason in ("ok", "code_unread") and len(guesses) == (look.reason == "ok")
    assert all(r["sku"] == f["name"] and r["code"] is None for r in guesses)
    absent = next(d for d in coded_planner.catalogue.drugs if d.name not in {s["name"] for s in f["manifest"]["skus"]})
    tote = {**f["manifest"], "skus": [*f["manifest"]["skus"], absent.name]}  # listed, but not in view
    plan = coded_planner.plan(*args[:4], absent.name, hires=f["hires"], manifest=tote)
    assert plan.reason == "code_unread" and plan.detections >= 1


def test_manifest_entries_resolve_against_the_policys_catalogue(coded_planner):
    """A manifest SKU is the policy catalogue's entry by name or GTIN; one it never saw is its GTIN and size."""
    from pharmapick.deploy.coded import tote_catalogue

    known = coded_planner.catalogue
    d0, d1 = known[0], known[1]
    new = {"name": "new_sku", "gtin": "4012345678901", "size_mm": [40, 90, 20]}
    cat, today = tote_catalogue({"today": "2026-12-18", "skus": [d0.name, d1.gtin, new]}, known)
    assert cat.names == [d0.name, d1.name, "new_sku"] and today == "2026-12-18"
    assert cat[0] == d0 and cat[1] == d1 and cat[2].size_mm == (90.0, 40.0, 20.0) and cat.by_gtin(new["gtin"]) == 2
    with pytest.raises(ValueError, match="not 4012345678901"):
        tote_catalogue([{"name": d0.name, "gtin": "4012345678901"}], known)


def test_sensor_image_windows_and_binning():
    """The window callback over a whole sensor image: the window, black beyond the sensor, block means when
    binned."""
    from pharmapick.deploy import SensorImage

    img = np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    view = SensorImage(img, 4)
    assert (view(10, 5, 7, 3, 1) == img[5:8, 10:17]).all()
    edge = view(55, 38, 10, 4, 1)
    assert edge.shape == (4, 10, 3) and (edge[:2, :5] == img[38:40, 55:60]).all() and not edge[2:].any()
    binned = view(2, 1, 5, 4, 3).astype(float)
    want = img[3:15, 6:21].reshape(4, 3, 5, 3, 3).mean(axis=(1, 3))
    assert binned.shape == (4, 5, 3) and np.abs(binned - want).max() <= 0.5


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: {**a, "hires": None}, "full-resolution sensor"),
        (lambda a: {**a, "view": lambda *x: None, "scale": 13}, "not both"),
        (lambda a: {**a, "hires": a["hires"][:-13]}, "not a whole multiple"),
        (lambda a: {**a, "hires": a["hires"][..., 0]}, "hires must be uint8"),
        (lambda a: {**a, "scale": 12}, "at scale 12"),
        (lambda a: {**a, "scale": 2.5}, "whole number"),
        (lambda a: {**a, "hires": None, "view": lambda *x: None}, "needs its scale"),
        (lambda a: {**a, "manifest": {"skus": a["manifest"]["skus"]}}, "needs today"),
        (lambda a: {**a, "today": "18.12.2026"}, "ISO date"),
        (lambda a: {**a, "manifest": {"today": "2026-12-18", "skus": []}}, "must list the tote's SKUs"),
        (lambda a: {**a, "manifest": {"items": []}}, "manifest must be"),
        (lambda a: {**a, "manifest": ["no_such_sku"], "today": "2026-12-18"}, "give its gtin and size_mm"),
        (lambda a: {**a, "manifest": [{"gtin": "4000000000001"}], "today": "2026-12-18"}, "check digit"),
        (lambda a: {**a, "manifest": [{"gtin": "4000000000006"}], "today": "2026-12-18"}, "give its size_mm"),
        (lambda a: {**a, "manifest": [a["manifest"]["skus"][0]] * 2, "today": "2026-12-18"}, "duplicate"),
        (lambda a: {**a, "drug": "aspirin_9000"}, "unknown drug 'aspirin_9000'; the tote's manifest"),
    ],
)
def test_bad_coded_inputs_are_one_line_errors(coded_planner, coded_frames, change, message):
    f = coded_frames[3]
    args = dict(
        rgb=f["rgb"],
        depth=f["depth"],
        intrinsics=f["intrinsics"],
        extrinsics=f["extrinsics"],
        drug=f["name"],
        hires=f["hires"],
        manifest=f["manifest"],
    )
    with pytest.raises(ValueError, match=message) as err:
        coded_planner.plan(**change(args))
    assert "\n" not in str(err.value)


def test_an_uncoded_policy_refuses_coded_inputs(planner, coded_frames):
    f = coded_frames[0]
    with pytest.raises(ValueError, match="for coded stock"):
        planner.plan(*plan_args(f)[:4], 0, hires=f["hires"])
    assert planner.describe()["identity"]["by"] == "detector"


@pytest.mark.slow  # three subprocesses, ~45 s
def test_deploy_frames_then_plan_on_coded_stock_as_the_docs_say(planner, tmp_path):
    """``deploy frames`` of a coded cell (held-out SKUs: never in the policy's catalogue) writes the hires image and
    the manifest; ``deploy plan`` on them, as docs/deploy.md writes it, plans the requested pack."""
    pack = coded_pack(planner, tmp_path / "pack")
    out = tmp_path / "frames"
    run = [sys.executable, "-m", "pharmapick.deploy"]
    r = subprocess.run(
        [*run, "frames", "--pack", str(pack), "--out", str(out), "--count", "1", "--seed", "9000001"]
        + ["catalogue.split=heldout"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    listing = json.loads((out / "frames.json").read_text())
    names = {p.name for p in out.iterdir()}
    assert {f"frame_0000_{k}" for k in ("rgb.png", "depth.png", "camera.json", "hires.png", "manifest.json")} <= names
    manifest = json.loads((out / "frame_0000_manifest.json").read_text())
    assert {"name": listing[0]["drug"], "gtin": listing[0]["gtin"]}.items() <= next(
        s for s in manifest["skus"] if s["name"] == listing[0]["drug"]
    ).items()
    assert all(s["name"] not in planner.catalogue.names for s in manifest["skus"])
    assert json.loads((out / "frame_0000_camera.json").read_text())["hires_scale"] == 13
    f = str(out / "frame_0000")
    r = subprocess.run(
        [*run, "plan", "--pack", str(pack), "--rgb", f"{f}_rgb.png", "--depth", f"{f}_depth.png"]
        + ["--camera", f"{f}_camera.json", "--hires", f"{f}_hires.png", "--manifest", f"{f}_manifest.json"]
        + ["--drug", listing[0]["drug"], "--top-k", "3"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    plan = json.loads(r.stdout.strip().splitlines()[-1])
    assert plan["reason"] == "ok" and len(plan["grasps"]) == 3 and plan["code"]["expiry"] >= manifest["today"]
    gtins = {s["name"]: s["gtin"] for s in manifest["skus"]}
    assert plan["code"]["gtin"] == gtins[listing[0]["drug"]].zfill(14)
    bad = subprocess.run(
        [
            *run,
            "plan",
            "--pack",
            str(pack),
            "--rgb",
            f"{f}_rgb.png",
            "--depth",
            f"{f}_depth.png",
            "--camera",
            f"{f}_camera.json",
            "--drug",
            listing[0]["drug"],
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert bad.returncode == 2 and bad.stderr.startswith("error:") and bad.stderr.strip().count("\n") == 0


def test_packs_and_exports_record_coded_stock(planner, tmp_path):
    from pharmapick.deploy import GraspPlanner
    from pharmapick.deploy.pack import pack_info

    pack = coded_pack(planner, tmp_path / "pack")
    info = pack_info(pack)["identity"]
    assert info["by"] == "code" and info["coded_stock"] and info["catalogue"]["source"] == "generated"
    assert info["skus"] == 1600 and "manifest" in info["gtin_table"]
    coded = GraspPlanner.from_pretrained(pack)
    assert coded.describe()["identity"]["by"] == "code"
    from pharmapick.deploy.pack import identity_info

    table = identity_info(coded.catalogue, coded.source.config, gtins=True)["gtins"]
    assert len(table) == 1600 and table[coded.catalogue[0].name] == coded.catalogue[0].gtin


@pytest.mark.slow
def test_export_of_a_coded_policy_plans_like_torch(planner, coded_planner, coded_frames, tmp_path):
    """The export records coded stock with its GTIN table and ships the class-agnostic detector; on onnxruntime it
    chooses the same pack and candidate as torch."""
    from pharmapick.deploy import GraspPlanner
    from pharmapick.export import export

    manifest = export(coded_pack(planner, tmp_path / "pack"), tmp_path / "export")
    assert manifest["identity"]["by"] == "code" and len(manifest["identity"]["gtins"]) == 1600
    onnx = GraspPlanner.from_export(tmp_path / "export")
    for f in coded_frames[:3]:
        a = onnx.plan(*plan_args(f), hires=f["hires"], manifest=f["manifest"])
        b = coded_planner.plan(*plan_args(f), hires=f["hires"], manifest=f["manifest"])
        assert a.reason == b.reason == "ok" and a.code == b.code and a.best.candidate == b.best.candidate
