"""``python -m pharmapick.deploy plan|replay|pack|frames``: the grasp planner from the command line.

* ``plan --rgb RGB --depth DEPTH --camera CAMERA.json --drug NAME [--top-k 5] [--checkpoint PATH | --pack DIR |
  --export DIR] [--device cpu|cuda|auto] [--resize]``: print the plan's JSON (frames in the format of
  :mod:`pharmapick.deploy.frames`; the shipped policy by default; ``--resize`` rescales a frame of another size and
  its K to the policy's); coded stock (a policy trained on ``catalogue=generated``) adds ``--hires F_hires.png
  --manifest F_manifest.json [--scale S] [--today YYYY-MM-DD]`` (the full-resolution sensor, the tote's SKUs and the
  dispensing date; the scale from the camera JSON's ``hires_scale`` by default, today from the manifest's);
* ``replay --mcap FILE [--phase eval|train|all] [--episodes N] [--out FILE.jsonl] [policy options]``: run the
  planner over a recorded episode log's frames (the camera as the policy knew it rides in each ``/grasp`` message)
  and compare its best grasp with what the policy did there: the same candidate, and the pose's distance. Evaluation
  attempts by default (training attempts act in a random candidate); an ``evaluate`` log of the same checkpoint
  with ``recording.image_format=png`` is the exact comparison (JPEG frames differ from what the policy saw);
* ``pack --checkpoint RUN --out DIR [--evaluation RESULT.json]``: write a policy pack (the networks and the config,
  no optimisers or replay) with the evaluation's figures beside it;
* ``frames --out DIR [--count N] [--seed S] [--pack DIR | --checkpoint PATH] [key=value ...]``: render frames of the
  simulated cell (the policy's own training cell, with train.py overrides) in the frame format, with
  ``frames.json`` listing each frame's requested drug (this command needs the simulator); a cell of coded stock
  (``catalogue=generated``) also writes each frame's ``_hires.png`` and ``_manifest.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pharmapick.validation import OneLineParser

__all__ = ["main"]


def _planner(args):
    from pharmapick.deploy.planner import GraspPlanner

    if args.export:
        return GraspPlanner.from_export(args.export)
    if args.checkpoint:
        return GraspPlanner.from_checkpoint(args.checkpoint, device=args.device)
    return GraspPlanner.from_pretrained(args.pack, device=args.device)


def _policy_args(p: argparse.ArgumentParser, export: bool = True) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--checkpoint", help="a training checkpoint or run directory")
    g.add_argument("--pack", help="a policy pack directory (default: the shipped one)")
    if export:
        g.add_argument("--export", help="an export directory (python -m pharmapick.export): onnxruntime")
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto (torch planners)")


def _plan(args) -> int:
    from pharmapick.deploy.frames import load_frame, resize_frame

    frame = load_frame(args.rgb, args.depth, args.camera, args.hires, args.manifest)
    planner = _planner(args)
    rgb, depth, K = frame.rgb, frame.depth, frame.K
    if args.resize and rgb.shape[:2] != planner.image_size:
        rgb, depth, K = resize_frame(rgb, depth, K, planner.image_size)
        frame.scale = None  # the hires image's ratio to the rescaled picture
    coded = frame.coded()
    if args.scale is not None:
        coded["scale"] = args.scale
    if args.today is not None:
        coded["today"] = args.today
    plan = planner.plan(
        rgb, depth, K, frame.T_world_cam, args.drug, top_k=args.top_k, table_height=frame.table_height, **coded
    )
    print(json.dumps(plan.to_dict()))
    return 0


def _replay(args) -> int:
    import numpy as np

    from pharmapick.recording.reader import read_episodes

    planner = _planner(args)
    rows, skipped, pose_mm, yaw_deg = [], 0, [], []
    for rec in read_episodes(args.mcap):
        if args.phase != "all" and rec.phase != args.phase:
            continue
        if args.episodes is not None and len(rows) + skipped >= args.episodes:
            break
        camera, rgb = rec.grasp.get("camera"), rec.rgb()
        if camera is None or rgb is None or rec.depth is None:
            skipped += 1  # a log from before the camera was recorded, or without images
            continue
        drug = rec.outcome.get("drug")
        plan = planner.plan(
            rgb, rec.depth, camera["K"], camera["T_world_cam"], drug, top_k=1, table_height=camera.get("table_height")
        )
        row = {
            "episode": rec.episode,
            "drug": drug,
            "reason": plan.reason,
            "policy_candidate": rec.grasp.get("candidate_index"),
            "planned_candidate": plan.best.candidate if plan.best else None,
        }
        if plan.best is not None and rec.grasp.get("pose"):
            d = np.subtract(plan.best.pose, rec.grasp["pose"])
            row["pose_mm"] = float(1e3 * np.linalg.norm(d[:3]))
            row["yaw_deg"] = float(np.degrees(abs((d[3] + np.pi / 2) % np.pi - np.pi / 2)))
            if row["planned_candidate"] == row["policy_candidate"]:
                pose_mm.append(row["pose_mm"])
                yaw_deg.append(row["yaw_deg"])
        rows.append(row)
    if args.out:
        Path(args.out).write_text("".join(json.dumps(r) + "\n" for r in rows))
    same = sum(r["planned_candidate"] == r["policy_candidate"] for r in rows)
    summary = {
        "mcap": str(args.mcap),
        "episodes": len(rows),
        "skipped_without_camera": skipped,
        "same_candidate": same,
        "same_candidate_rate": round(same / len(rows), 4) if rows else None,
        "no_plan": sum(r["planned_candidate"] is None for r in rows),
        "pose_mm_p50": round(float(np.median(pose_mm)), 3) if pose_mm else None,
        "pose_mm_max": round(float(np.max(pose_mm)), 3) if pose_mm else None,
        "yaw_deg_max": round(float(np.max(yaw_deg)), 3) if yaw_deg else None,
        "planner": planner.describe(),
    }
    print(json.dumps(summary))
    return 0


def _pack(args) -> int:
    from pharmapick.deploy.pack import write_pack

    evaluation = None
    if args.evaluation:
        result = json.loads(Path(args.evaluation).read_text())
        keys = (
            "success_rate",
            "ci95",
            "episodes",
            "first_seed",
            "mispicks",
            "dispensed_mispicks",
            "per_drug",
            "reasons",
        )
        evaluation = {k: result[k] for k in keys if k in result}
        evaluation["command"] = (
            f"python -m pharmapick.evaluate checkpoint={args.checkpoint} episodes={result.get('episodes')} "
            f"seed={result.get('first_seed')} recording.mode=off"
        )
    print(write_pack(args.checkpoint, args.out, evaluation))
    return 0


def _frames(args, overrides: list[str]) -> int:
    from pharmapick.deploy.frames import render_frames, save_frame
    from pharmapick.deploy.pack import load_pack
    from pharmapick.training.checkpoint import read_meta

    config = read_meta(args.checkpoint)["config"] if args.checkpoint else load_pack(args.pack).config
    listing = []
    for i, (f, drug) in enumerate(render_frames(config, args.count, args.seed, overrides)):
        name = f"frame_{i:04d}"
        save_frame(args.out, name, f.rgb, f.depth, f.K, f.T_world_cam, f.table_height, **f.coded())
        entry = {"frame": name, "drug": drug, "seed": args.seed + i}
        if f.manifest is not None:  # coded stock: the requested SKU's GTIN too
            entry["gtin"] = next(s["gtin"] for s in f.manifest["skus"] if s["name"] == drug)
        listing.append(entry)
    (Path(args.out) / "frames.json").write_text(json.dumps(listing, indent=1) + "\n")
    print(f"{args.count} frames in {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point: bad arguments, unreadable files and bad frames are one line on stderr and exit status 2."""
    parser = OneLineParser(prog="python -m pharmapick.deploy", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan grasps on a frame and print the JSON")
    p.add_argument("--rgb", required=True)
    p.add_argument("--depth", required=True)
    p.add_argument("--camera", required=True)
    p.add_argument("--drug", required=True)
    p.add_argument("--top-k", type=int, default=5)
    p.add_argument("--resize", action="store_true", help="rescale a frame of another size (and K) to the policy's")
    p.add_argument("--hires", help="coded stock: the full-resolution sensor image (PNG or .npy)")
    p.add_argument("--scale", type=int, help="coded stock: sensor pixels per picture pixel (default: the camera's)")
    p.add_argument("--manifest", help="coded stock: the tote's manifest JSON (its SKUs and today)")
    p.add_argument("--today", help="coded stock: the dispensing date, YYYY-MM-DD (default: the manifest's)")
    _policy_args(p)
    r = sub.add_parser("replay", help="plan over a recorded log's frames and compare with what the policy did")
    r.add_argument("--mcap", required=True, help="an episodes.mcap (or a directory of episode logs)")
    r.add_argument("--phase", choices=("eval", "train", "all"), default="eval")
    r.add_argument("--episodes", type=int, default=None, help="at most this many episodes")
    r.add_argument("--out", default=None, help="write one JSON line per episode here")
    _policy_args(r)
    k = sub.add_parser("pack", help="write a policy pack from a training checkpoint")
    k.add_argument("--checkpoint", required=True)
    k.add_argument("--out", required=True)
    k.add_argument("--evaluation", help="an evaluate result.json whose figures go beside the pack")
    f = sub.add_parser("frames", help="render frames of the simulated cell in the frame format")
    f.add_argument("--out", required=True)
    f.add_argument("--count", type=int, default=10)
    f.add_argument("--seed", type=int, default=9_000_000)
    _policy_args(f, export=False)
    args, rest = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    if rest and args.command != "frames":
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    from pharmapick.training.checkpoint import CheckpointError

    try:
        if args.command == "plan":
            return _plan(args)
        if args.command == "pack":
            return _pack(args)
        if args.command == "replay":
            return _replay(args)
        return _frames(args, rest)
    except (OSError, ValueError, CheckpointError) as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
