"""Why a policy fails, per drug: ``python -m pharmapick.analysis.diagnose checkpoint=PATH [episodes=N] [k=v ...]``.

Tells learner error, candidate choice and action-space limits apart. On fresh evaluation scenes (the same ones
``evaluate`` uses, ``seed=`` moves them), every episode is run twice on identical scenes (same seed and episode
index, so the same boxes and perception noise):

* **policy**: the checkpoint's inference policy (critic-argmax candidate, clean actor);
* **bound**: the ground-truth top-face-centre grasp mapped into the candidate that contains it best
  (``grasp_to_action``, clipped to [-1, 1]), i.e. the best action the candidates + action space can express.

Per drug it reports the policy's and the bound's success, the policy grasp's offset from the true top-face centre
along / across the pack's long axis (median |mm|), the spread of the actor's ``nx``, ``ny`` (std and max |n|), how
often the critic chose the bound's candidate (``best_candidate_rate``), how often the chosen candidate can reach
the true centre at all (``chosen_reachable_rate``), and the mean action-space distance between the actor's
``(nx, ny)`` and the oracle's in the chosen candidate (``mean_action_gap``: learner error given the candidate).
Prints one JSON object; ``table=true`` also prints a table. The remaining arguments are train.py overrides, as for
``evaluate``.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from pharmapick.perception.action_mapping import ActionMappingConfig, grasp_to_action
from pharmapick.perception.grasp_metrics import world_top_face_rect
from pharmapick.perception.selection import apply_selection

__all__ = ["OracleCandidatePolicy", "top_face_pose", "main"]


def top_face_pose(td: TensorDictBase) -> tuple[np.ndarray, np.ndarray]:
    """(x, y, z, yaw) of the requested pack's true top-face centre and the unit long axis (x, y), from ``td``."""
    slot = int(td["target_slot"].reshape(-1)[0])
    pose, size = td["box_pose"][slot].double().numpy(), td["box_size"][slot].double().numpy()
    x, y, _L, _W, yaw = world_top_face_rect(pose, size)
    return np.array([x, y, pose[2] + size[2] / 2, yaw]), np.array([np.cos(yaw), np.sin(yaw)])


class OracleCandidatePolicy(TensorDictModuleBase):
    """Acts with the ground-truth top-face-centre grasp inside the candidate that needs the smallest |(nx, ny)|."""

    in_keys = ["candidate_boxes", "candidate_mask", "box_pose", "box_size", "target_slot", "depth"]
    out_keys = ["action", "candidate_index", "candidate_box", "observation"]

    def __init__(self, mapping: ActionMappingConfig) -> None:
        super().__init__()
        self.mapping = mapping

    def actions(self, td: TensorDictBase) -> np.ndarray:
        """The (unclipped) action [K, 6] that reaches the oracle grasp from each candidate."""
        pose, _ = top_face_pose(td)
        boxes = td["candidate_boxes"].double().numpy()
        K, T = td["intrinsics"].double().numpy(), td["extrinsics"].double().numpy()
        with np.errstate(divide="ignore", invalid="ignore"):  # padded (masked) candidates have zero size
            return grasp_to_action(
                np.broadcast_to(pose, (len(boxes), 4)), boxes, td["depth"].numpy(), K, T, self.mapping
            )

    def action_in(self, td: TensorDictBase, k: int) -> np.ndarray:
        """The (unclipped) action that reaches the oracle grasp from candidate ``k``."""
        return np.nan_to_num(self.actions(td)[k])

    def best(self, td: TensorDictBase) -> tuple[int, np.ndarray]:
        """The best candidate's index and the (unclipped) action that reaches the oracle grasp from it."""
        mask = td["candidate_mask"].numpy()
        if not mask.any():
            return 0, np.zeros(6)
        actions = self.actions(td)
        reach = np.where(mask, np.abs(actions[:, :2]).max(axis=1), np.inf)
        k = int(np.argmin(reach))
        return k, np.nan_to_num(actions[k])

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Select the best candidate and act on the oracle grasp there."""
        k, action = self.best(td)
        td = apply_selection(td, torch.tensor(k))
        td.set("action", torch.as_tensor(np.clip(action, -1, 1), dtype=torch.float32))
        return td


def _rollout(env, policy, seed: int) -> TensorDictBase:
    env.set_seed(seed)
    return env.rollout(1, policy, break_when_any_done=True)[0]


def diagnose(policy, bound: OracleCandidatePolicy, env, bound_env, episodes: int, first_seed: int) -> dict:
    """Run both policies on ``episodes`` identical scene pairs and aggregate per drug."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    names = [d.name for d in env.base_env.catalogue.drugs]
    rows: dict[str, list[dict]] = {}
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for i in range(episodes):
            td = _rollout(env, policy, first_seed + i)
            tb = _rollout(bound_env, bound, first_seed + i)
            drug = names[int(td["target_drug"].reshape(-1)[0])]
            best_k, best_action = bound.best(td)
            chosen_k = int(td["candidate_index"].reshape(-1)[0])
            here = bound.action_in(td, chosen_k)  # what the actor should have output in the chosen candidate
            pose, axis = top_face_pose(td)
            d = td["next", "grasp_pose"][:2].double().numpy() - pose[:2]
            a = td["action"].double().numpy()
            rows.setdefault(drug, []).append(
                {
                    "success": bool(td["next", "outcome", "success"]),
                    "bound_success": bool(tb["next", "outcome", "success"]),
                    "perception_ok": bool(td["perception_ok"]),
                    "along_mm": abs(float(d @ axis)) * 1e3,
                    "across_mm": abs(float(d @ np.array([-axis[1], axis[0]]))) * 1e3,
                    "nx": float(a[0]),
                    "ny": float(a[1]),
                    "best_candidate": chosen_k == best_k,
                    "chosen_reachable": bool(np.abs(here[:2]).max() <= 1),
                    "bound_reachable": bool(np.abs(best_action[:2]).max() <= 1),
                    "action_gap": float(np.abs(a[:2] - np.clip(here[:2], -1, 1)).max()),
                }
            )
    return {drug: _summary(r) for drug, r in sorted(rows.items())} | {"all": _summary(sum(rows.values(), []))}


def _summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["perception_ok"]] or rows
    col = {k: np.array([r[k] for r in ok], dtype=float) for k in ok[0]}
    return {
        "episodes": len(rows),
        "success": round(float(np.mean([r["success"] for r in rows])), 3),
        "bound_success": round(float(np.mean([r["bound_success"] for r in rows])), 3),
        "median_along_mm": round(float(np.median(col["along_mm"])), 1),
        "median_across_mm": round(float(np.median(col["across_mm"])), 1),
        "nx_std": round(float(col["nx"].std()), 3),
        "ny_std": round(float(col["ny"].std()), 3),
        "max_abs_nxy": round(float(np.abs(np.concatenate([col["nx"], col["ny"]])).max()), 3),
        "best_candidate_rate": round(float(col["best_candidate"].mean()), 3),
        "chosen_reachable_rate": round(float(col["chosen_reachable"].mean()), 3),
        "bound_reachable_rate": round(float(col["bound_reachable"].mean()), 3),
        "mean_action_gap": round(float(col["action_gap"].mean()), 3),
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; bad input is a one-line error and exit status 2."""
    from pharmapick.analysis.evaluate import checkpoint_job, trained_agent
    from pharmapick.training.factories import make_eval_policy, make_pick_env
    from pharmapick.validation import asks_for_help

    argv = list(sys.argv[1:] if argv is None else argv)
    if asks_for_help(argv, __doc__):
        return 0
    tables = [a.split("=", 1)[1] for a in argv if a.startswith("table=")]
    table = bool(tables) and tables[-1] == "true"
    try:
        for value in tables:
            if value not in ("true", "false"):
                raise ValueError(f"table={value}: must be one of true, false")
        job = checkpoint_job([a for a in argv if not a.startswith("table=")], default_episodes=200)
        if "workers" in job.own:
            raise ValueError("workers= is evaluate's option: diagnose runs its episodes in this process")
    except ValueError as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    cfg, episodes, first_seed = job.cfg, job.episodes, job.first_seed
    env = make_pick_env(cfg, seed=first_seed, selection="first", evaluation=True)
    bound_env = make_pick_env(cfg, seed=first_seed, selection="first", evaluation=True)
    try:
        p = cfg.perception
        mapping = ActionMappingConfig(depth_range_m=p.depth_range_m, depth_offset_m=p.depth_offset_m)
        policy = make_eval_policy(trained_agent(job, env))
        report = diagnose(policy, OracleCandidatePolicy(mapping), env, bound_env, episodes, first_seed)
    finally:
        env.close()
        bound_env.close()
    if table:
        print(format_table(report), file=sys.stderr)
    print(json.dumps({"checkpoint": str(job.ckpt_dir), "episodes": episodes, "per_drug": report}))
    return 0


def format_table(report: dict[str, dict]) -> str:
    """The per-drug report as a text table: one row per drug, each column as wide as its name or widest value."""
    keys = list(report["all"])
    cells = {drug: [f"{row[k]}" for k in keys] for drug, row in report.items()}
    widths = [max(len(k), *(len(c[i]) for c in cells.values())) for i, k in enumerate(keys)]
    first = max(4, *(len(d) for d in cells))
    lines = [f"{'drug':{first}s} " + " ".join(f"{k:>{w}s}" for k, w in zip(keys, widths, strict=True))]
    for drug, row in cells.items():
        lines.append(f"{drug:{first}s} " + " ".join(f"{c:>{w}s}" for c, w in zip(row, widths, strict=True)))
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
