"""Identity benchmark: does perception choose a pack of the requested SKU, the right lot by FEFO, before any grasp?

``run(args)`` builds train.py's cell for ``env=SCENE catalogue=generated`` (``--split``, ``--randomization``; the
default image-only pipeline: the learned detector, identity by the packs' codes, calibrated cells) and, for
``--requests`` fresh requests of ``--seed``, runs perception as an episode's first step does (no policy, no grasp).
The pack perception chose is the true pack whose whole top face best overlaps the chosen detection (rotated-box
IoU, the simulator's poses through the true camera). Figures:

* ``chosen_right_sku``: of the requests where a pack was chosen, the share whose pack is of the requested SKU (the
  scanner after the lift is the last check; this is the choice before it); ``chosen_expired``: chosen packs that are
  expired (must be 0);
* ``code_unread_uncovered``: the share of requests whose SKU has an uncovered pack (a spot the cup's pads fit on,
  :meth:`~pharmapick.sim.cell.sensing.Sensing.pickable_slots`) that end ``code_unread``;
* ``fefo_kept`` of ``fefo_applies`` (several unexpired lots of the SKU pickable; a miss is counted by cause:
  ``fefo_broken`` an earlier lot's code showed, ``fefo_covered`` only behind covered codes);
* ``reasons``: each request's perception status; ``chosen_by`` / ``right_sku_by``: how identity knew the chosen
  pack (its code, or its appearance where no code of the SKU read) and the share of right SKUs each way;
  ``perception_ms``: the perception step per request.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from pharmapick.bench.codes import add_coded_scene_arguments, coded_perception_env
from pharmapick.validation import Allowed, checked

__all__ = ["add_arguments", "check", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the identity benchmark's options."""
    add_coded_scene_arguments(parser, randomization="shifted")
    parser.add_argument("--requests", type=checked(int, Allowed(ge=1)), default=400, help="fresh requests")
    parser.add_argument("--detector", choices=("learned", "oracle"), default="learned", help="detector group option")
    parser.add_argument("--progress", action="store_true", help="a progress bar on stderr")


def check(args: argparse.Namespace) -> str | None:
    """Rules between options (none)."""
    return None


def _chosen_slot(box: np.ndarray, task, K: np.ndarray, T: np.ndarray) -> int:
    """The slot whose whole top face (true pose, true camera) best overlaps the detection ``box`` [5]; -1 none."""
    from pharmapick.perception.detector.data import top_face_corners, true_boxes
    from pharmapick.perception.grasp_metrics import rect_iou

    state = task.box_state()
    truth = true_boxes(top_face_corners(state["pose"], state["size"], K, T))
    iou = np.array([rect_iou(t, box) for t in truth])
    return int(iou.argmax()) if iou.size and iou.max() > 0.1 else -1


def _chosen_source(td, identify) -> str:
    """How identity knew the chosen detection: ``code`` or ``appearance`` (its read in the identifier's last reads)."""
    box = td["target_box"].numpy().reshape(5)
    dets = td["detections"].numpy()[td["detection_mask"].numpy()]
    for read in getattr(identify, "last_reads", []):
        if read.index < len(dets) and np.allclose(dets[read.index, :5], box) and read.source:
            return read.source
    return "code"


def run(args: argparse.Namespace) -> dict:
    """Perceive fresh requests and score the choice; the figures as a dict."""
    from tqdm import tqdm

    from pharmapick.perception.transforms import PerceptionStatus

    env = coded_perception_env(args, args.detector)
    task, identify = env.base_env.task, env.transform[0].identify
    reasons: Counter = Counter()
    by_source: Counter = Counter()
    tally = Counter()
    seconds = 0.0
    misses = []
    try:
        for r in tqdm(range(args.requests), disable=not args.progress, desc="requests"):
            t0 = time.perf_counter()
            td = env.reset()
            seconds += time.perf_counter() - t0
            status = PerceptionStatus(int(td["perception_reason"].reshape(-1)[0]))
            reasons[status.name.lower()] += 1
            pickable = task.sensing.pickable_slots()
            shows = {s: task.sensing.code_shows(s) for s in pickable}
            if pickable:
                tally["uncovered"] += 1
                tally["code_unread_uncovered"] += status == PerceptionStatus.CODE_UNREAD
            if status not in (PerceptionStatus.OK, PerceptionStatus.NO_CANDIDATES):
                continue
            cap = task.sensing.last_capture
            slot = _chosen_slot(td["target_box"].numpy().reshape(5), task, cap["intrinsics"], cap["extrinsics"])
            tally["chosen"] += 1
            right = slot >= 0 and task.pick.slot_drugs[slot] == task.pick.target_drug
            tally["right"] += right
            source = _chosen_source(td, identify)
            by_source[f"{source}_chosen"] += 1
            by_source[f"{source}_right"] += right
            code = task.stock.pack_code(slot) if slot >= 0 else None
            tally["expired"] += bool(code is not None and code.expired(task.pick.today))
            if not right:
                misses.append({"request": r, "chosen_slot": slot, "identity": source})
            verdict = task.stock.fefo_verdict(slot, shows) if right else -1
            if verdict >= 0:
                tally["fefo_applies"] += 1
                tally["fefo_kept"] += verdict == 1
                tally["fefo_broken"] += verdict == 0
                tally["fefo_covered"] += verdict == 2
    finally:
        env.close()
    chosen, uncovered = tally["chosen"], tally["uncovered"]
    return {
        "scene": args.scene,
        "split": args.split,
        "randomization": args.randomization,
        "detector": args.detector,
        "seed": args.seed,
        "requests": args.requests,
        "chosen": chosen,
        "chosen_right_sku": tally["right"] / chosen if chosen else None,
        "chosen_expired": tally["expired"],
        "uncovered_requests": uncovered,
        "code_unread_uncovered": tally["code_unread_uncovered"] / uncovered if uncovered else None,
        "fefo_applies": tally["fefo_applies"],
        "fefo_kept": tally["fefo_kept"] / tally["fefo_applies"] if tally["fefo_applies"] else None,
        "fefo_broken": tally["fefo_broken"],
        "fefo_covered": tally["fefo_covered"],
        "reasons": dict(reasons),
        "chosen_by": {k: by_source[f"{k}_chosen"] for k in ("code", "appearance") if by_source[f"{k}_chosen"]},
        "right_sku_by": {
            k: by_source[f"{k}_right"] / by_source[f"{k}_chosen"]
            for k in ("code", "appearance")
            if by_source[f"{k}_chosen"]
        },
        "wrong_sku_chosen": misses[:20],
        "perception_ms": 1e3 * seconds / args.requests,
    }
