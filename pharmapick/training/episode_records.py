"""From collected tensordicts to per-episode records: MCAP logging and training statistics."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tensordict import TensorDictBase

from pharmapick.perception.transforms import IDENTITY_SOURCES
from pharmapick.sim.faults import FAULT_REASONS
from pharmapick.sim.interlock import VERDICTS
from pharmapick.sim.outcomes import REASONS
from pharmapick.sim.randomization import DRAW_FIELDS

TRAIN_REASONS = tuple(r for r in REASONS if r != "success")
"""The outcome reasons logged as ``train/reason_<name>`` (the share of a batch's attempts): every failure reason
of :data:`~pharmapick.sim.outcomes.REASONS` (success is ``train/success_rate``)."""


def _identity(det: np.ndarray, identity: np.ndarray | None, names: list[str]) -> dict:
    """A recorded detection's ``drug`` (what the cell believed it is: the SKU its code or appearance names, the
    detector's class, or ``pack`` where nothing is known) and ``identity`` (how: IDENTITY_SOURCES)."""
    if identity is None:  # a record without identities: the detector's class
        k, source = int(det[5]), "detector"
    else:
        k, source = int(identity[0]), IDENTITY_SOURCES[int(identity[1])]
    name = names[k] if 0 <= k < len(names) and source != "none" else "pack"
    return {"drug": name, "identity": source}


def reason_name(code: int) -> str:
    """Outcome reason string for an outcome code."""
    return REASONS[code] if 0 <= code < len(REASONS) else "none"


def verdict_name(code: int) -> str:
    """The interlock's verdict for a verdict code ("" when it did not run)."""
    return VERDICTS[code] if 0 <= code < len(VERDICTS) else ""


def batch_stats(batch: TensorDictBase) -> dict[str, float]:
    """train/... statistics of the attempts in a collected batch."""
    flat = batch.reshape(-1)
    out = flat["next", "outcome"]
    n = flat.shape[0]
    counts = Counter(REASONS[r] for r in out["reason"].reshape(-1).tolist() if r >= 0)
    stats = {
        "train/success_rate": float(out["success"].float().mean()),
        "train/mispick_rate": float(out["mispick"].float().mean()),
        "train/dispensed_mispick_rate": counts["wrong_drug"] / n,
        "train/reward_mean": float(flat["next", "reward"].mean()),
        "train/perception_ok": float(flat["perception_ok"].float().mean()),
        "train/lift_height": float(out["lift_height"].mean()),
    }
    for name in TRAIN_REASONS:
        stats[f"train/reason_{name}"] = counts[name] / n
    return stats


def record_steps(
    recorder,
    steps: TensorDictBase,
    *,
    phase: str,
    first_episode: int,
    step: int,
    catalogue,
    scene: str,
    q_values: np.ndarray | None = None,
) -> int:
    """Write each attempt of `steps` (flat [N]) to the MCAP recorder; returns how many were written."""
    if recorder is None:
        return 0
    names = [d.name for d in catalogue.drugs]
    written = 0
    for i in range(steps.shape[0]):
        ep = first_episode + i
        if not recorder.wants(ep, phase):
            continue
        td = steps[i]
        nxt = td["next"]
        shown = td["detection_mask"].numpy()
        dets = td["detections"].numpy()[shown]
        identity = td["detection_identity"].numpy()[shown] if "detection_identity" in td.keys() else None
        detections = [
            {
                "cx": d[0],
                "cy": d[1],
                "w": d[2],
                "h": d[3],
                "theta": d[4],
                **_identity(d, None if identity is None else identity[k], names),
                "confidence": d[6],
            }
            for k, d in enumerate(dets)
        ]
        boxes = td["candidate_boxes"].numpy()[td["candidate_mask"].numpy()]
        out = nxt["outcome"]
        drug = int(td["target_drug"])
        grasp = {
            "action": td["action"].tolist(),
            "pose": nxt["grasp_pose"].tolist(),
            "rect": nxt["grasp_rect"].tolist(),
            "candidate_index": int(td["candidate_index"].reshape(-1)[0]),
            "q_value": None if q_values is None else float(q_values[i]),
            "camera": {  # what the policy was told of the camera: replay plans on the frame with it
                "K": td["intrinsics"].tolist(),
                "T_world_cam": td["extrinsics"].tolist(),
                "table_height": float(td["table_height"].reshape(-1)[0]),
            },
        }
        outcome = {
            "reward": float(nxt["reward"]),
            "success": bool(out["success"]),
            "mispick": bool(out["mispick"]),
            "force": float(out["force"]),
            "lift_height": float(out["lift_height"]),
            "tilt_deg": float(out["tilt_deg"]),
            "held_mass_g": float(out["held_mass_g"]),
            "motion_s": float(out["motion_s"]) if "motion_s" in out.keys() else 0.0,
            "interlock": verdict_name(int(out["interlock"])),
            "reason": reason_name(int(out["reason"])),
            "drug": names[drug] if 0 <= drug < len(names) else "unknown",
            "scene": scene,
        }
        if "request" in td.keys():  # a scene that persists: the request's place in its order, the packs it saw
            outcome["request"] = int(td["request"].reshape(-1)[0])
            outcome["motion"] = int(td["motion"].reshape(-1)[0]) if "motion" in td.keys() else 0
            outcome["packs_left"] = int((td["box_drug"] >= 0).sum())
        for key in ("faults", "faults_injected"):  # the cell's faults (pharmapick.sim.faults), only where there were
            mask = int(out[key]) if key in out.keys() else 0
            if mask:
                outcome[key] = [name for k, name in enumerate(FAULT_REASONS) if mask >> k & 1]
        pack = lifted_pack(td, catalogue)
        if pack is not None:  # printed codes: the lifted pack's identity as printed
            outcome["pack"] = pack
        written += recorder.record_episode(
            episode=ep,
            step=step,
            phase=phase,
            rgb=td["rgb"].numpy(),
            depth=td["depth"].numpy()[..., 0],
            detections=detections,
            candidates=boxes,
            chosen=grasp["candidate_index"],
            grasp=grasp,
            outcome=outcome,
            randomization=_draws(td),
        )
    return written


def _draws(td: TensorDictBase) -> dict[str, float] | None:
    """The attempt's randomization draws by name (None when the observation has none)."""
    if "randomization" not in td.keys():
        return None
    return dict(zip(DRAW_FIELDS, (round(float(v), 6) for v in td["randomization"].tolist()), strict=True))


def eval_recorder(recorder, *, step: int, catalogue, scene: str) -> Callable[[int, TensorDictBase], None] | None:
    """An ``on_episode`` callback for :func:`~pharmapick.training.evaluation.evaluate` that writes each evaluation
    attempt as it ends (episode i = evaluation scene i); None without a recorder."""
    if recorder is None:
        return None

    def record(i: int, td: TensorDictBase) -> None:
        record_steps(
            recorder, td.unsqueeze(0), phase="eval", first_episode=i, step=step, catalogue=catalogue, scene=scene
        )

    return record


AUDIT_FILE = "audit.jsonl"
"""The run's dispensing audit (printed codes): one JSON line per dispensed pack."""


def dispense_records(steps: TensorDictBase, catalogue, *, phase: str, first_episode: int, step: int) -> list[dict]:
    """One audit record per attempt of ``steps`` (flat [N]) that dispensed a pack with a printed code: its GTIN,
    batch, expiry and serial, the FEFO verdict (1 kept, 0 broken, -1 not applicable) and whether it had expired."""
    out = steps["next", "outcome"]
    if "serial" not in out.keys():
        return []
    records = []
    for i in np.flatnonzero(out["success"].reshape(-1).numpy()):
        pack = lifted_pack(steps[int(i)], catalogue)
        if pack is not None:
            records.append({"phase": phase, "step": step, "episode": first_episode + int(i), **pack})
    return records


def lifted_pack(td: TensorDictBase, catalogue) -> dict | None:
    """The identity printed on the pack one attempt (unbatched) lifted: its drug (the lifted slot's, which is not the
    requested one after a mis-pick), GTIN, batch, expiry and serial, the FEFO verdict and whether it had expired;
    None when nothing was lifted or the packs carry no codes."""
    out = td["next", "outcome"]
    if "serial" not in out.keys() or int(out["serial"]) < 0 or int(out["lifted_slot"]) < 0:
        return None
    sku = catalogue[int(td["box_drug"].reshape(-1)[int(out["lifted_slot"])])]
    lot = sku.lots[int(out["lot"])]
    return {
        "drug": sku.name,
        "gtin": sku.gtin.zfill(14),
        "batch": lot.batch,
        "expiry": lot.expiry,
        "serial": f"{int(out['serial']):012d}",
        "fefo": int(out["fefo"]),
        "expired": bool(out["expired"]),
    }


class AuditLog:
    """``RUN/audit.jsonl``, appended per batch and flushed; a resumed run first drops what came after its
    checkpoint (records of episodes >= the resumed attempts), so every dispense is there once."""

    def __init__(self, run_dir: Path, resume_attempts: int = 0):
        self.path = Path(run_dir) / AUDIT_FILE
        if self.path.exists() and resume_attempts >= 0:
            kept = [line for line in self.path.read_text().splitlines() if _episode(line) < resume_attempts]
            tmp = self.path.with_suffix(".jsonl.tmp")
            tmp.write_text("".join(line + "\n" for line in kept))
            tmp.replace(self.path)
        self.dispensed = 0

    def write(self, records: list[dict]) -> None:
        """Append the records (one line each) and flush them."""
        if not records:
            return
        with self.path.open("a") as f:
            f.writelines(json.dumps(r) + "\n" for r in records)
        self.dispensed += len(records)


def _episode(line: str) -> int:
    try:
        return int(json.loads(line)["episode"])
    except (ValueError, KeyError, TypeError):
        return 1 << 62  # a torn last line (kill -9 mid-write) goes
