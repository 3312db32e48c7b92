"""Printed-code benchmark: how often each pack's GS1 DataMatrix reads from rendered pixels, and what a read costs.

``run(args)`` builds train.py's cell for ``env=SCENE catalogue=generated`` (``--split``; ``--randomization``) and,
for ``--episodes`` fresh scenes of ``--seed``, reads the code of every pack the exact oracle boxes (the instance
segmentation) show with at least ``MIN_VISIBLE_PX`` pixels, as perception reads it
(:meth:`~pharmapick.perception.codes.CodeIdentifier.read_view`: every code of the view in one pass, spots located
on the picture and decoded from small full-resolution windows), and scans every pack's bottom face as the
interlock's scan tunnel does (the pack alone in view). Figures: ``read_rate`` (reads that give the printed code),
``misreads`` (reads that give another code: must be 0), ``read_ms`` (per pack, the view's pass shared out),
``view_ms`` and ``windows_per_view`` (the pass), ``cached_windows`` (a second request on the same view: must be 0),
and the same for the scanner (``scanner_cameras``: cameras read per scan); reads of packs with >= 95% of their top
face seen are also given apart. ``--per-detection`` also reads each pack alone, as the reader did before one pass
(:meth:`~pharmapick.perception.codes.CodeIdentifier.read`), for comparison (``per_detection``).

FEFO from perception: in each scene, every SKU whose packs the cup can take (pickable) show two or more unexpired
expiries in their codes (codes no pack lies on) is requested of the reader
(:class:`~pharmapick.perception.codes.CodeIdentifier`, reading the view afresh as a request on a new tote does) and
its choice judged as evaluations judge a dispense (:meth:`~pharmapick.sim.cell.stock.Stock.fefo_verdict`):
``fefo_rate`` = kept / requests where FEFO applies, ``fefo_code_hidden`` (broken only by packs whose code no camera
above could see: not counted as misses), ``fefo_codes_covered`` (SKUs left out: two or more unexpired expiries among
its pickable packs, fewer than two with the code showing), ``fefo_chose_unpickable`` (the earliest unexpired pack in
view was chosen, but it is too covered for the cup: kept for FEFO, a pick that would fail), ``fefo_misses`` by cause
and ``fefo_miss_list`` (scene, SKU, cause).
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from pharmapick.perception.detector.metrics import MIN_VISIBLE_PX
from pharmapick.sim.stock import SPLITS
from pharmapick.training.config import RANDOMIZATION_PRESETS, TrainConfig
from pharmapick.validation import Allowed, checked, option

__all__ = ["add_arguments", "add_coded_scene_arguments", "check", "coded_perception_env", "run"]


def add_coded_scene_arguments(parser: argparse.ArgumentParser, randomization: str = "standard") -> None:
    """The options of a benchmark on a coded cell (``--scene``, ``--split``, ``--seed``, ``--randomization``):
    the code, appearance and identity benchmarks'."""
    parser.add_argument("--scene", choices=("multi_drug", "clutter", "tote"), default="tote", help="env group option")
    parser.add_argument("--split", choices=SPLITS, default="heldout", help="catalogue.split (default %(default)s)")
    parser.add_argument("--seed", **option(TrainConfig, "seed"))
    parser.add_argument("--randomization", choices=RANDOMIZATION_PRESETS, default=randomization)


def coded_perception_env(args: argparse.Namespace, detector: str = "oracle"):
    """train.py's perception env for ``env=SCENE catalogue=generated catalogue.split=SPLIT randomization=R
    detector=DETECTOR`` under ``--seed`` (:func:`add_coded_scene_arguments`)."""
    from pharmapick.envs.stack import make_perception_env
    from pharmapick.training.config import compose_config
    from pharmapick.training.factories import make_base_env

    cfg = compose_config(
        [
            f"env={args.scene}",
            "catalogue=generated",
            f"catalogue.split={args.split}",
            f"randomization={args.randomization}",
            f"detector={detector}",
        ]
    )
    return make_perception_env(seed=args.seed, perception=cfg.perception, base_env=make_base_env(cfg, args.seed))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the code benchmark's options."""
    add_coded_scene_arguments(parser)
    parser.add_argument("--episodes", type=checked(int, Allowed(ge=1)), default=20, help="scenes read")
    parser.add_argument("--per-detection", action="store_true", help="also read each pack alone (the former reader)")


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none)."""
    return None


def run(args: argparse.Namespace) -> dict:
    """Read every visible pack's code in fresh scenes; the figures as a dict."""
    from pharmapick.perception.detectors import ORACLE_EXACT, Frame, OracleDetector

    env = coded_perception_env(args)
    task, ident = env.base_env.task, env.transform[0].identify.codes
    oracle = OracleDetector(error=ORACLE_EXACT)
    per_det = bool(getattr(args, "per_detection", False))
    n = dict.fromkeys(("reads", "right", "wrong", "whole", "whole_right", "scans", "scans_right", "scans_wrong"), 0)
    n.update(dict.fromkeys(("old_right", "old_wrong", "windows", "cached", "cameras", "views"), 0))
    n.update(fefo_requests=0, fefo_kept=0, fefo_hidden=0, fefo_unpickable=0, fefo_covered=0, fefo_miss_list=[])
    misses: dict[str, int] = {}
    view_s = old_s = scan_s = 0.0
    try:
        for _ in range(args.episodes):
            td = env.reset()
            frame = Frame.from_mapping({k: v.numpy() for k, v in td.items() if k != "outcome"})
            shape = frame.depth.shape[:2]
            seg = frame.segmentation
            dets = oracle(frame)
            ident.last_view, ident.last_windows = None, 0  # read the view afresh, as a new picture is
            t0 = time.perf_counter()
            reads = ident.read_view(frame, dets)
            view_s += time.perf_counter() - t0
            n["views"] += 1
            n["windows"] += ident.last_windows
            ident.last_windows = 0
            ident.read_view(frame, dets)  # the same view again: nothing new to read
            n["cached"] += ident.last_windows
            for det, read in zip(dets, reads, strict=True):
                seen = int((seg == det.slot + 1).sum())
                if seen < MIN_VISIBLE_PX:
                    continue
                truth, code = task.stock.pack_code(det.slot), read.code
                n["reads"] += 1
                n["right"] += code == truth
                n["wrong"] += code is not None and code != truth
                full = seen >= 0.95 * _face_px(task, det.slot, frame)
                n["whole"] += full
                n["whole_right"] += full and code == truth
                if per_det:
                    t0 = time.perf_counter()
                    old = ident.read(det, shape, seg == det.slot + 1)
                    old_s += time.perf_counter() - t0
                    n["old_right"] += old == truth
                    n["old_wrong"] += old is not None and old != truth
                t0 = time.perf_counter()
                scanned = task.stock.scan_held(det.slot)
                scan_s += time.perf_counter() - t0
                n["cameras"] += task.stock.last_scan_cameras
                n["scans"] += 1
                n["scans_right"] += scanned == truth
                n["scans_wrong"] += scanned is not None and scanned != truth
            _fefo(task, ident, frame, dets, reads, n, misses)
    finally:
        env.close()
    reads = max(n["reads"], 1)
    out = {
        "scene": args.scene,
        "split": args.split,
        "randomization": args.randomization,
        "episodes": args.episodes,
        "packs_read": n["reads"],
        "read_rate": n["right"] / reads,
        "misreads": n["wrong"],
        "read_rate_whole_face": n["whole_right"] / max(n["whole"], 1),
        "whole_face_packs": n["whole"],
        "read_ms": 1e3 * view_s / reads,
        "view_ms": 1e3 * view_s / max(n["views"], 1),
        "windows_per_view": n["windows"] / max(n["views"], 1),
        "cached_windows": n["cached"],
        "code_scale": task.stock.code_scale,
        "scanner_rate": n["scans_right"] / max(n["scans"], 1),
        "scanner_misreads": n["scans_wrong"],
        "scan_ms": 1e3 * scan_s / max(n["scans"], 1),
        "scanner_cameras": n["cameras"] / max(n["scans"], 1),
        "fefo_requests": n["fefo_requests"],
        "fefo_rate": n["fefo_kept"] / max(n["fefo_requests"], 1),
        "fefo_code_hidden": n["fefo_hidden"],
        "fefo_chose_unpickable": n["fefo_unpickable"],
        "fefo_codes_covered": n["fefo_covered"],
        "fefo_misses": misses,
        "fefo_miss_list": n["fefo_miss_list"],
    }
    if per_det:
        out["per_detection"] = {
            "read_rate": n["old_right"] / reads,
            "misreads": n["old_wrong"],
            "read_ms": 1e3 * old_s / reads,
        }
    return out


def _fefo(task, ident, frame, dets, reads, n: dict, misses: dict[str, int]) -> None:
    """Request every SKU of the scene whose pickable packs hold two or more unexpired expiries; judge the reader's
    choice as an evaluation judges a dispense (``Stock.fefo_verdict``), and count misses by cause."""
    from pharmapick.perception.transforms import PerceptionStatus

    pick, stock, sensing = task.pick, task.stock, task.sensing
    target = pick.target_slot
    slot_of = [d.slot for d in dets]
    try:
        for drug in sorted(set(int(k) for k in pick.slot_drugs)):
            pick.target_slot = [int(k) for k in pick.slot_drugs].index(drug)  # a request for this SKU
            pickable = sensing.pickable_slots()
            shows = {s: sensing.code_shows(s) for s in pickable}
            expiry = {s: stock.pack_code(s).expiry for s in pickable}
            if len({e for e in expiry.values() if e >= pick.today}) < 2:
                continue
            if len({e for s, e in expiry.items() if e >= pick.today and shows[s]}) < 2:
                n["fefo_covered"] += 1  # no camera above sees two of its expiries: perception has nothing to order
                continue
            n["fefo_requests"] += 1
            ident.last_view = None  # as the env's request on a fresh tote: only what it reads itself
            chosen, status = ident(frame, dets, drug)
            if chosen is None:
                cause = f"nothing chosen ({PerceptionStatus(status).name.lower()})"
            else:
                slot = slot_of[next(i for i, d in enumerate(dets) if d is chosen)]
                verdict = stock.fefo_verdict(slot, shows)
                if verdict == 1:
                    n["fefo_kept"] += 1
                    continue
                if verdict == 2:
                    n["fefo_hidden"] += 1
                    n["fefo_kept"] += 1  # no camera above could have seen the earlier pack's code
                    continue
                if slot not in pickable:
                    code = stock.pack_code(slot)
                    first = min((e for s, e in expiry.items() if e >= pick.today and shows[s]), default=None)
                    if not code.expired(pick.today) and (first is None or code.expiry <= first):
                        n["fefo_kept"] += 1  # the earliest in view, but partly covered: the cup cannot take it
                        n["fefo_unpickable"] += 1
                        continue
                    cause = "chose a later pack the cup cannot take"
                else:
                    earlier = [
                        s for s in pickable if pick.today <= stock.pack_code(s).expiry < stock.pack_code(slot).expiry
                    ]
                    seen = [s for s in earlier if shows[s]]
                    unread = [s for s in seen if s in slot_of and ident.last_reads[slot_of.index(s)].code is None]
                    cause = "an earlier pack's showing code did not read" if unread else "an earlier pack not read"
            misses[cause] = misses.get(cause, 0) + 1
            n["fefo_miss_list"].append({"episode": n["views"] - 1, "sku": pick.catalogue[drug].name, "cause": cause})
    finally:
        pick.target_slot = target
        sensing.pickable_slots()


def _face_px(task, slot: int, frame) -> float:
    """The pixels the slot's whole top face covers in the picture (from its pose and size, no occlusion)."""
    from pharmapick.perception.detector.data import top_face_corners

    state = task.box_state()
    corners = top_face_corners(
        state["pose"][slot : slot + 1], state["size"][slot : slot + 1], frame.K, frame.T_world_cam
    )
    return float(abs(cv2.contourArea(corners[0].astype(np.float32))))
