"""Deterministic evaluation on fixed evaluation seeds: success rate (95% Wilson interval), mis-picks (every wrong pack
lifted; of them the ones dispensed and the ones the interlock caught), requested packs too covered to attempt, and the
paper's grasp-detection accuracy (Cornell rectangle metric and suction-point accuracy) on sim ground truth.

The predicted grasp rectangle for the Cornell metric follows the paper's suction setting: it is centred on
the grasp pixel the policy chose, with the detected drug's width, length and orientation ("w, h and theta are
obtained from the characteristics of the medicine box"); the ground truth is the requested drug's true top
face projected into the image. Suction-point accuracy checks the world grasp point against the inner 50% of
the true top face.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pharmapick.perception.camera import world_to_pixel
from pharmapick.perception.detectors import canonical_box
from pharmapick.perception.grasp_metrics import cornell_success, suction_point_success, world_top_face_rect
from pharmapick.sim.faults import FAULT_REASONS
from pharmapick.sim.outcomes import FINAL_REASONS, REASONS
from pharmapick.sim.randomization import DRAW_FIELDS
from pharmapick.stats import wilson_interval
from pharmapick.training.eval_workers import EvalWorkers, episodes_per_seed, run_episode


def image_top_face_rect(td: TensorDictBase) -> np.ndarray:
    """The requested drug's true top face as an image rectangle (cx, cy, w, h, theta) in pixels."""
    slot = int(td["target_slot"].reshape(-1)[0])
    pose = td["box_pose"][slot].double().numpy()
    size = td["box_size"][slot].double().numpy()
    x, y, L, W, yaw = world_top_face_rect(pose, size)
    z = pose[2] + size[2] / 2
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[x + c * a - s * b, y + s * a + c * b, z] for a in (-L / 2, L / 2) for b in (-W / 2, W / 2)])
    # Through the true camera: the face where it is in the picture, whatever camera perception was told.
    K = td["true_intrinsics"] if "true_intrinsics" in td.keys() else td["intrinsics"]
    T = td["true_extrinsics"] if "true_extrinsics" in td.keys() else td["extrinsics"]
    uv, _ = world_to_pixel(corners, K.double().numpy(), T.double().numpy())
    (cx, cy), (w, h), ang = cv2.minAreaRect(uv.astype(np.float32))
    return np.array(canonical_box(cx, cy, w, h, np.deg2rad(ang)))  # w >= h, as detections are


def grasp_metrics(step: TensorDictBase) -> dict[str, bool]:
    """Cornell and suction-point correctness of one executed step (unbatched tensordict from a rollout)."""
    if not bool(step["perception_ok"].reshape(-1)[0]):
        return {"cornell": False, "suction_point": False}
    nxt = step["next"]
    rect = nxt["grasp_rect"].double().numpy()
    target = step["target_box"].double().numpy()
    pred = np.array([rect[0], rect[1], target[2], target[3], target[4]])
    truth = image_top_face_rect(step)
    slot = int(step["target_slot"].reshape(-1)[0])
    face = world_top_face_rect(step["box_pose"][slot].double().numpy(), step["box_size"][slot].double().numpy())
    point = nxt["grasp_pose"][:2].double().numpy()
    return {"cornell": cornell_success(pred, truth), "suction_point": bool(suction_point_success(point, face))}


@dataclass
class RequestTally:
    """Requests as their attempts arrive (a request not served is tried again, up to ``max_motions`` attempts:
    :attr:`SceneConfig.motions_per_request <pharmapick.sim.scenes.SceneConfig.motions_per_request>`). A request ends
    fulfilled at its first success; unfulfilled after an attempt that ends it (a wrong pack dispensed, nothing the
    robot could attempt: :data:`~pharmapick.sim.outcomes.FINAL_REASONS`), when its attempts run out, or when the next
    attempt starts another request (its scene was set up again); one still open when the evaluation ends is counted
    apart (``open``)."""

    max_motions: int = 1
    requests: int = 0
    """Requests ended."""
    fulfilled: int = 0
    motions_fulfilled: int = 0
    """Attempts the fulfilled requests took, in all."""
    open: int = 0
    """Attempts of the request still open (0: none)."""
    robot_s: float = 0.0
    """Simulated robot motion of every attempt (s): what the requests cost, the unfulfilled ones' included."""

    def add(self, motion: int, success: bool, reason: str, seconds: float = 0.0) -> None:
        """One attempt: its index among its request's, whether it served the request, its reason and its
        simulated motion (s)."""
        if motion == 0 and self.open:
            self._end(False)
        self.open += 1
        self.robot_s += seconds
        if success:
            self._end(True)
        elif reason in FINAL_REASONS or self.open >= self.max_motions:
            self._end(False)

    def _end(self, fulfilled: bool) -> None:
        self.requests += 1
        self.fulfilled += fulfilled
        self.motions_fulfilled += self.open if fulfilled else 0
        self.open = 0

    def metrics(self) -> dict[str, float]:
        """``eval/requests``, ``eval/fulfilled_rate`` with its Wilson interval, ``eval/motions_per_fulfilled`` and
        ``eval/robot_s_per_fulfilled`` (the simulated motion of all attempts over the fulfilled requests)."""
        lo, hi = wilson_interval(self.fulfilled, self.requests)
        return {
            "eval/requests": float(self.requests),
            "eval/fulfilled_rate": self.fulfilled / max(self.requests, 1),
            "eval/fulfilled_ci95_low": lo,
            "eval/fulfilled_ci95_high": hi,
            "eval/motions_per_fulfilled": self.motions_fulfilled / max(self.fulfilled, 1),
            "eval/robot_s_per_fulfilled": self.robot_s / max(self.fulfilled, 1),
        }


@dataclass
class EvalResult:
    """Aggregated evaluation figures (keys become eval/... metrics)."""

    episodes: int
    successes: int
    mispicks: int
    """Attempts that lifted a pack of another drug (dispensed or caught)."""
    cornell: int
    suction_point: int
    seconds: float
    reasons: dict[str, int] = field(default_factory=dict)
    per_drug: dict[str, dict[str, int]] = field(default_factory=dict)
    """Requested drug -> {"episodes", "successes", "mispicks", "dispensed_mispicks"}."""
    told_error: tuple[float, float] = (0.0, 0.0)
    """Mean over the attempts of how far the camera pose perception was told was from the truth (mm, degrees)."""
    stock: dict[str, int] = field(default_factory=dict)
    """Printed codes: ``fefo_kept`` and ``fefo_applicable`` (dispenses where packs of two unexpired expiries of the
    requested drug were pickable, their codes showing, and how many took the earliest), ``fefo_code_hidden``
    (dispenses that missed an earlier expiry only because that pack's code was covered), ``expired_dispensed``
    (must be 0)."""
    requests: RequestTally = field(default_factory=RequestTally)
    """The requests the attempts served (each attempt one when a request gets one attempt)."""
    faults: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per fault (:data:`~pharmapick.sim.faults.FAULT_REASONS`): ``injected`` (attempts it bit), ``detected`` (of
    them, the cell noticed it), ``failed`` (attempts it ended: their reason) and ``succeeded`` (faulted attempts
    that still succeeded); empty without faults."""
    unfaulted: tuple[int, int] = (0, 0)
    """(attempts no fault bit, of them successes)."""

    @property
    def dispensed_mispicks(self) -> int:
        """Wrong packs that left the bin (``wrong_drug``): the dispensing errors."""
        return self.reasons.get("wrong_drug", 0)

    @property
    def caught_mispicks(self) -> int:
        """Wrong packs lifted that the interlock caught and put back (``mispick_caught``)."""
        return self.reasons.get("mispick_caught", 0)

    @property
    def target_occluded(self) -> int:
        """Episodes whose requested drug showed no graspable top face (nothing attempted)."""
        return self.reasons.get("target_occluded", 0)

    def metrics(self) -> dict[str, float]:
        """Flat metrics dict for the logger."""
        n = max(self.episodes, 1)
        lo, hi = wilson_interval(self.successes, self.episodes)
        out = {
            "eval/success_rate": self.successes / n,
            "eval/success_ci95_low": lo,
            "eval/success_ci95_high": hi,
            "eval/told_camera_error_mm": self.told_error[0],
            "eval/told_camera_error_deg": self.told_error[1],
            "eval/mispicks": float(self.mispicks),
            "eval/mispick_rate": self.mispicks / n,
            "eval/dispensed_mispicks": float(self.dispensed_mispicks),
            "eval/caught_mispicks": float(self.caught_mispicks),
            "eval/target_occluded": float(self.target_occluded),
            "eval/success_rate_unoccluded": self.successes / max(self.episodes - self.target_occluded, 1),
            "eval/cornell_accuracy": self.cornell / n,
            "eval/suction_point_accuracy": self.suction_point / n,
            "eval/episodes": float(self.episodes),
            "time/eval_attempts_per_s": self.episodes / max(self.seconds, 1e-9),
        }
        for r, c in self.reasons.items():
            out[f"eval/reason_{r}"] = c / n
        if self.stock:
            out["eval/expired_dispensed"] = float(self.stock.get("expired_dispensed", 0))
            out["eval/fefo_applicable"] = float(self.stock.get("fefo_applicable", 0))
            if self.stock.get("fefo_applicable", 0):  # no rate where FEFO never applied (one pack per drug)
                out["eval/fefo_rate"] = self.stock.get("fefo_kept", 0) / self.stock["fefo_applicable"]
            out["eval/fefo_code_hidden"] = float(self.stock.get("fefo_code_hidden", 0))
        out.update(self.requests.metrics())
        n0, s0 = self.unfaulted
        lo, hi = wilson_interval(s0, n0)
        out["eval/unfaulted_success_rate"] = s0 / max(n0, 1)
        out["eval/unfaulted_success_ci95_low"], out["eval/unfaulted_success_ci95_high"] = lo, hi
        for name, row in self.faults.items():
            for k, v in row.items():
                out[f"eval/fault_{name}_{k}"] = float(v)
        return out


_DRUG_KEYS = ("episodes", "successes", "mispicks", "dispensed_mispicks")
_FAULT_KEYS = ("injected", "detected", "failed", "succeeded")


def _local_steps(policy, env, episodes: int, first_seed: int, k: int):
    """The evaluation's attempts in this process: a scene set up on each seed block's first episode (``k`` per seed)."""
    for i in range(episodes):
        yield run_episode(policy, env, first_seed + i, fresh=i % k == 0)


def evaluate(
    policy,
    env,
    episodes: int,
    first_seed: int,
    on_episode: Callable[[int, TensorDictBase], None] | None = None,
    workers: EvalWorkers | None = None,
) -> EvalResult:
    """Run `episodes` deterministic attempts, episode i on evaluation seed first_seed + i (a scene that persists
    across attempts: episode i runs on the scene set up on seed ``first_seed + i - i % k`` as the episodes between
    left it, ``k`` = :func:`~pharmapick.training.eval_workers.episodes_per_seed`); ``on_episode(i, td)``
    sees each attempt as it ends (e.g. to record it), so nothing of an attempt is kept past it. With ``workers``
    the attempts run in those processes (on the weights of the agent they serve; ``policy`` is not used) and arrive
    here in episode order: the same result."""
    successes = mispicks = cornell = suction = 0
    told_mm = told_deg = 0.0
    told_at = (DRAW_FIELDS.index("told_error_mm"), DRAW_FIELDS.index("told_error_deg"))
    reasons: dict[str, int] = {}
    per_drug: dict[str, dict[str, int]] = {}
    stock: dict[str, int] = {}
    faults: dict[str, dict[str, int]] = {}
    unfaulted = [0, 0]
    names = [d.name for d in env.base_env.catalogue.drugs]
    if workers is not None:
        workers.wait_ready()  # their start-up is not evaluation time
    t0 = time.perf_counter()
    tally = RequestTally(int(env.base_env.task.scene.motions_per_request))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        if workers is not None:
            steps = workers.episodes(episodes, first_seed)
        else:
            steps = _local_steps(policy, env, episodes, first_seed, episodes_per_seed(env.base_env.task.scene))
        for i, td in enumerate(steps):
            out = td["next", "outcome"]
            successes += bool(out["success"])
            mispicks += bool(out["mispick"])
            reason = REASONS[int(out["reason"])] if int(out["reason"]) >= 0 else "none"
            reasons[reason] = reasons.get(reason, 0) + 1
            motion = int(td["motion"].reshape(-1)[0]) if "motion" in td.keys() else 0
            seconds = float(out["motion_s"].reshape(-1)[0]) if "motion_s" in out.keys() else 0.0
            tally.add(motion, bool(out["success"]), reason, seconds)
            row = per_drug.setdefault(names[int(td["target_drug"].reshape(-1)[0])], dict.fromkeys(_DRUG_KEYS, 0))
            row["episodes"] += 1
            row["successes"] += bool(out["success"])
            row["mispicks"] += bool(out["mispick"])
            row["dispensed_mispicks"] += reason == "wrong_drug"
            if "fefo" in out.keys():
                fefo = int(out["fefo"])
                stock["fefo_applicable"] = stock.get("fefo_applicable", 0) + (fefo in (0, 1))
                stock["fefo_kept"] = stock.get("fefo_kept", 0) + (fefo == 1)
                stock["fefo_code_hidden"] = stock.get("fefo_code_hidden", 0) + (fefo == 2)
                stock["expired_dispensed"] = stock.get("expired_dispensed", 0) + bool(out["expired"])
            bit = int(out["faults_injected"]) if "faults_injected" in out.keys() else 0
            seen = int(out["faults"]) if "faults" in out.keys() else 0
            if not bit:
                unfaulted[0] += 1
                unfaulted[1] += bool(out["success"])
            for b, name in enumerate(FAULT_REASONS):
                if (bit | seen) >> b & 1:
                    row = faults.setdefault(name, dict.fromkeys(_FAULT_KEYS, 0))
                    row["injected"] += bit >> b & 1
                    row["detected"] += seen >> b & 1
                    row["failed"] += reason == name
                    row["succeeded"] += bool(out["success"]) and bool(bit >> b & 1)
            if "randomization" in td.keys():
                draws = td["randomization"].reshape(-1)
                told_mm += float(draws[told_at[0]])
                told_deg += float(draws[told_at[1]])
            g = grasp_metrics(td)
            cornell += g["cornell"]
            suction += g["suction_point"]
            if on_episode is not None:
                on_episode(i, td)
    seconds = time.perf_counter() - t0
    per_drug = dict(sorted(per_drug.items()))
    told = (told_mm / max(episodes, 1), told_deg / max(episodes, 1))
    return EvalResult(
        episodes,
        successes,
        mispicks,
        cornell,
        suction,
        seconds,
        reasons,
        per_drug,
        told,
        stock,
        tally,
        dict(sorted(faults.items())),
        (unfaulted[0], unfaulted[1]),
    )
