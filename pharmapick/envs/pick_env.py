"""The TorchRL environment over PharmacyPick: one grasp attempt per episode (the paper's T = 1).

A scene may persist across episodes (``scene.order_size`` > 1, e.g. ``env=tote``: a work order of requests against
one tote): after each step the pack it dispensed leaves, the cup lets go, the robot parks and the rest settles
where it fell (:meth:`~pharmapick.sim.task.PharmacyPick.finish_request`); the next reset serves the order's next
request on that scene, and sets a new one up when the order ends, no pack is left, or the env is reseeded.
``request`` [1] is the request's index in its order (0: the scene was set up for it), ``motion`` [1] the attempt's
index among its request's (a request not served is tried again, ``scene.motions_per_request``) and ``box_drug`` is
-1 for a slot whose pack has left; ``order_state`` (float64) is the scene between two requests, from which
:meth:`~pharmapick.sim.task.PharmacyPick.restore_scene` goes on exactly (a resumed training's workers do).

Observation (unbatched): ``rgb`` uint8 [H, W, 3] (top-left origin), ``depth`` float32 [H, W, 1] (metres),
``segmentation`` int64 [H, W, 1] (slot + 1, 0 = table), ``intrinsics`` [3, 3], ``extrinsics`` [4, 4]
(T_world_cam, OpenCV camera frame), ``table_height`` [1], ``target_slot`` / ``target_drug`` [1], and the ground
truth ``box_drug`` [N], ``box_pose`` [N, 7] (x, y, z, qw, qx, qy, qz), ``box_size`` [N, 3] used by the oracle
detector and the grasp metrics, ``episode`` [1] (the episode index that, with the seed, fixes the scene) and
``randomization`` [len(DRAW_FIELDS)] (this episode's domain-randomization draws,
:data:`~pharmapick.sim.randomization.DRAW_FIELDS`).
``intrinsics`` and ``extrinsics`` are what perception is told (the calibration's under ``calibration: estimate``);
``true_intrinsics`` and ``true_extrinsics`` are the simulator's camera (ground truth, as ``box_pose``: for metrics).
The action is the world grasp pose (x, y, z, yaw). A step runs the attempt and
writes the reward (+1 / -1) and an ``outcome`` sub-tensordict (success, mispick, reason code, lift height,
force, tilt, contact, the interlock's weighed mass and verdict code; with printed codes the lifted pack's ``lot``
and ``serial``, whether it had ``expired`` and the ``fefo`` verdict
(:meth:`~pharmapick.sim.cell.stock.Stock.fefo_verdict`); -1 otherwise), and the cell's faults as bit masks of
:data:`~pharmapick.sim.faults.FAULT_REASONS`: ``faults`` (what the cell noticed) and ``faults_injected`` (what bit:
ground truth, for metrics). A picture the cell rejects (a frame fault past its retakes) ends the step with the
fault's reason before any motion. A requested drug with no graspable visible top
face (:meth:`~pharmapick.sim.cell.sensing.Sensing.target_occluded`) ends the step as ``target_occluded`` before any
motion (with ``scene.move_aside`` and a motion left, the cell moves a covering pack aside instead: ``moved_aside``,
the policy's action unused; so too where the pack perception chose, ``target_box``, has a pack on it or leans on
one, :func:`~pharmapick.sim.cell.clearing.burdened`), and one perception found no candidate for as
``perception_failed``. The episode then terminates; the terminal observation repeats the pre-grasp picture (nothing
reads it when T = 1) unless ``render_terminal=True``.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import robosuite
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

import pharmapick.sim.task  # noqa: F401  (registers PharmacyPick with robosuite)
from pharmapick.seeding import begin_worker_episode
from pharmapick.sim.catalogue import Catalogue
from pharmapick.sim.cell.config import CellConfig
from pharmapick.sim.faults import FaultsConfig, fault_mask
from pharmapick.sim.interlock import VERDICTS
from pharmapick.sim.outcomes import REASON_CODE, REASONS, GraspCriteria
from pharmapick.sim.randomization import DRAW_FIELDS, RandomizationConfig
from pharmapick.sim.robots import make_robot
from pharmapick.sim.scenes import SceneConfig, make_scene
from pharmapick.sim.stock import CatalogueConfig


class PharmacyPickEnv(EnvBase):
    """TorchRL EnvBase around the robosuite PharmacyPick task."""

    batch_locked = True

    def __init__(
        self,
        scene: str | SceneConfig | dict = "multi_drug",
        robot: str = "gantry",
        seed: int | None = None,
        catalogue: Catalogue | None = None,
        criteria: GraspCriteria | None = None,
        cell: CellConfig | None = None,
        today: str = CatalogueConfig.today,
        render_terminal: bool = False,
        device: str = "cpu",
    ):
        super().__init__(device=device, batch_size=torch.Size([]))
        spec = make_robot(robot)
        self.robot = robot
        self.render_terminal = render_terminal
        self.task = robosuite.make(
            "PharmacyPick",
            robots=spec,
            scene=scene,
            catalogue=catalogue,
            criteria=criteria,
            cell=cell,
            seed=seed,
            today=today,
        )
        self.catalogue = self.task.catalogue
        self._make_specs()
        self._last_obs: TensorDict | None = None
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        t = self.task
        h, w, n = t.sensing.height, t.sensing.width, t.scene.n_boxes
        nd = len(self.catalogue)
        f32 = torch.float32
        self.observation_spec = Composite(
            rgb=Bounded(0, 255, (h, w, 3), dtype=torch.uint8),
            depth=Unbounded((h, w, 1), dtype=f32),
            segmentation=Bounded(0, n, (h, w, 1), dtype=torch.int64),
            intrinsics=Unbounded((3, 3), dtype=f32),
            extrinsics=Unbounded((4, 4), dtype=f32),
            true_intrinsics=Unbounded((3, 3), dtype=f32),
            true_extrinsics=Unbounded((4, 4), dtype=f32),
            table_height=Unbounded((1,), dtype=f32),
            target_slot=Bounded(0, n - 1, (1,), dtype=torch.int64),
            target_drug=Bounded(0, nd - 1, (1,), dtype=torch.int64),
            box_drug=Bounded(-1, nd - 1, (n,), dtype=torch.int64),
            box_pose=Unbounded((n, 7), dtype=f32),
            box_size=Unbounded((n, 3), dtype=f32),
            episode=Unbounded((1,), dtype=torch.int64),
            request=Unbounded((1,), dtype=torch.int64),
            motion=Unbounded((1,), dtype=torch.int64),
            order_state=Unbounded((len(t.scene_snapshot()),), dtype=torch.float64),
            randomization=Unbounded((len(DRAW_FIELDS),), dtype=f32),
            outcome=Composite(
                success=Binary(1, shape=(1,), dtype=torch.bool),
                mispick=Binary(1, shape=(1,), dtype=torch.bool),
                contact=Binary(1, shape=(1,), dtype=torch.bool),
                reason=Bounded(-1, len(REASONS) - 1, (1,), dtype=torch.int64),
                lifted_slot=Bounded(-1, n - 1, (1,), dtype=torch.int64),
                lift_height=Unbounded((1,), dtype=f32),
                force=Unbounded((1,), dtype=f32),
                tilt_deg=Unbounded((1,), dtype=f32),
                held_mass_g=Unbounded((1,), dtype=f32),
                motion_s=Unbounded((1,), dtype=f32),
                interlock=Bounded(-1, len(VERDICTS) - 1, (1,), dtype=torch.int64),
                fefo=Bounded(-1, 2, (1,), dtype=torch.int64),
                lot=Unbounded((1,), dtype=torch.int64),
                serial=Unbounded((1,), dtype=torch.int64),
                expired=Binary(1, shape=(1,), dtype=torch.bool),
                faults=Unbounded((1,), dtype=torch.int64),
                faults_injected=Unbounded((1,), dtype=torch.int64),
            ),
        )
        lo, hi = self.workspace_bounds()
        self.action_spec = Bounded(torch.tensor(lo, dtype=f32), torch.tensor(hi, dtype=f32), (4,), dtype=f32)
        self.reward_spec = Unbounded((1,), dtype=f32)
        self.done_spec = Composite(
            done=Binary(1, shape=(1,), dtype=torch.bool),
            terminated=Binary(1, shape=(1,), dtype=torch.bool),
            truncated=Binary(1, shape=(1,), dtype=torch.bool),
        )

    def workspace_bounds(self) -> tuple[list[float], list[float]]:
        """(low, high) of a grasp pose (x, y, z, yaw) over the table; outside is a failed attempt."""
        return self.task.workspace_bounds()

    # ------------------------------------------------------------------------------------------ rollout
    def _observation(self) -> TensorDict:
        t = self.task
        cap = t.sensing.capture()
        st = t.box_state()
        summary = t.randomization_summary()
        f32 = torch.float32
        td = TensorDict(
            rgb=torch.from_numpy(cap["rgb"]),
            depth=torch.from_numpy(cap["depth"]).unsqueeze(-1),
            segmentation=torch.from_numpy(cap["segmentation"]).unsqueeze(-1),
            intrinsics=torch.as_tensor(cap["intrinsics"], dtype=f32),
            extrinsics=torch.as_tensor(cap["extrinsics"], dtype=f32),
            true_intrinsics=torch.as_tensor(cap["true_intrinsics"], dtype=f32),
            true_extrinsics=torch.as_tensor(cap["true_extrinsics"], dtype=f32),
            table_height=torch.tensor([t.table_z], dtype=f32),
            target_slot=torch.tensor([t.target_slot]),
            target_drug=torch.tensor([t.target_drug]),
            box_drug=torch.as_tensor(np.where(t.pick.present, st["drug"], -1), dtype=torch.int64),
            box_pose=torch.as_tensor(st["pose"], dtype=f32),
            box_size=torch.as_tensor(st["size"], dtype=f32),
            episode=torch.tensor([t.seeds.current_episode]),
            request=torch.tensor([t.placement.order.request]),
            motion=torch.tensor([t.placement.order.motion]),
            order_state=torch.from_numpy(t.scene_snapshot()),
            randomization=torch.tensor([summary[k] for k in DRAW_FIELDS], dtype=f32),
            batch_size=[],
        )
        return td

    @staticmethod
    def _outcome_td(out: dict | None) -> TensorDict:
        out = out or {}
        f32 = torch.float32
        return TensorDict(
            success=torch.tensor([bool(out.get("success", False))]),
            mispick=torch.tensor([bool(out.get("mispick", False))]),
            contact=torch.tensor([bool(out.get("contact", False))]),
            reason=torch.tensor([REASON_CODE[out["reason"]] if "reason" in out else -1]),
            lifted_slot=torch.tensor([int(out.get("lifted_slot", -1))]),
            lift_height=torch.tensor([float(out.get("lift_height", 0.0))], dtype=f32),
            force=torch.tensor([float(out.get("force", 0.0))], dtype=f32),
            tilt_deg=torch.tensor([float(out.get("tilt_deg", 0.0))], dtype=f32),
            held_mass_g=torch.tensor([float(out.get("held_mass_g", 0.0))], dtype=f32),
            motion_s=torch.tensor([float(out.get("sim_time", 0.0))], dtype=f32),
            interlock=torch.tensor([VERDICTS.index(out["interlock"]) if out.get("interlock") else -1]),
            fefo=torch.tensor([int(out.get("fefo", -1))]),
            lot=torch.tensor([int(out.get("lot", -1))]),
            serial=torch.tensor([int(out.get("serial", -1))]),
            expired=torch.tensor([bool(out.get("expired", False))]),
            faults=torch.tensor([int(out.get("faults", 0))]),
            faults_injected=torch.tensor([int(out.get("faults_injected", 0))]),
            batch_size=[],
        )

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        self.task.fast_reset()
        begin_worker_episode(self.task.seeds.current_episode)  # a collection worker's draws: this episode's own
        obs = self._observation()
        self._last_obs = obs.clone()
        obs["outcome"] = self._outcome_td(None)
        false = torch.zeros(1, dtype=torch.bool)
        obs.update({"done": false.clone(), "terminated": false.clone(), "truncated": false.clone()})
        return obs

    def _step(self, tensordict: TensorDict) -> TensorDict:
        pose = tensordict["action"].detach().cpu().double().numpy().reshape(-1)
        perceived = tensordict.get("perception_ok", None)
        task = self.task
        pickable = task.sensing.pickable_slots(first=not (task.codes or task.scene.move_aside))
        shows = {slot: task.sensing.code_shows(slot) for slot in pickable} if task.codes else {}  # before moving
        if task.sensing.frame_verdict:
            # The cell does not trust its picture (a frame fault outlasted the retakes, or its camera moved and
            # could not be recalibrated): no pick on it.
            out = {"success": False, "reason": task.sensing.frame_verdict, "mispick": False, "pose": pose.tolist()}
            task.faults.failed = out["reason"]
        elif not pickable:
            # Nothing of the requested drug the cup can seal on is in view: the cell moves a covering pack aside
            # where it may (the request's next motion picks), else no motion, not a grasp failure.
            out = task.move_aside() or {"success": False, "reason": "target_occluded", "pose": pose.tolist()}
            out["mispick"] = False
        elif perceived is not None and not bool(perceived.all()):
            # Perception found no candidate for the requested drug (or, reading codes, none unexpired): nothing
            # sensible to grasp, a failed episode with perception's reason.
            code = tensordict.get("perception_outcome", None)
            reason = REASONS[int(code.reshape(-1)[0])] if code is not None else "perception_failed"
            out = {"success": False, "reason": reason, "mispick": False, "pose": pose.tolist()}
        else:
            # The pack perception chose has a pack on it, or leans on one: the cell frees it first where it may.
            box = tensordict.get("target_box", None)
            chosen = task.sensing.requested_slot_at(*box.reshape(-1)[:2].tolist()) if box is not None else None
            out = (task.move_aside(chosen) if chosen is not None else None) or task.execute_grasp(pose)
        if task.codes:
            lifted = int(out.get("lifted_slot", -1))
            out["fefo"] = task.stock.fefo_verdict(lifted, shows) if out.get("success") else -1
            code = task.stock.pack_code(lifted) if lifted >= 0 else None
            out["lot"] = task.pick.slot_lots[lifted] if code is not None else -1
            out["serial"] = int(code.serial) if code is not None else -1
            out["expired"] = bool(code is not None and out.get("success") and code.expired(task.pick.today))
        out["faults"] = fault_mask(task.faults.detected)  # what the cell noticed (pharmapick.sim.faults)
        out["faults_injected"] = fault_mask(task.faults.injected)  # what bit (ground truth, for metrics)
        nxt = self._observation() if self.render_terminal else self._last_obs.clone()
        task.finish_request(out)  # a scene that persists: the dispensed pack leaves, the rest settles
        nxt["order_state"] = torch.from_numpy(task.scene_snapshot())
        nxt["outcome"] = self._outcome_td(out)
        nxt["reward"] = torch.tensor([1.0 if out["success"] else -1.0], dtype=torch.float32)
        true = torch.ones(1, dtype=torch.bool)
        nxt.update({"done": true.clone(), "terminated": true.clone(), "truncated": ~true})
        self.last_outcome = out
        return nxt

    def _set_seed(self, seed: int | None) -> None:
        self.task.reseed(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        try:
            self.task.close()
        finally:
            super().close(raise_if_closed=raise_if_closed)


def make_env(
    scene: str | SceneConfig | dict = "multi_drug",
    robot: str = "gantry",
    seed: int | None = None,
    **overrides,
) -> PharmacyPickEnv:
    """Build the TorchRL environment from keywords: overrides may name scene fields (:class:`SceneConfig`), grasp
    criteria (:class:`GraspCriteria`), cell options (:class:`CellConfig`; ``randomization`` also as a dict of its
    fields), ``catalogue`` (a :class:`Catalogue` or its config list), ``today`` and ``render_terminal``."""
    parts = {}
    for part, cls in (("scene", SceneConfig), ("criteria", GraspCriteria), ("cell", CellConfig)):
        names = {f.name for f in fields(cls)}
        parts[part] = {k: overrides.pop(k) for k in list(overrides) if k in names}
    catalogue = overrides.pop("catalogue", None)
    if catalogue is not None and not isinstance(catalogue, Catalogue):
        catalogue = Catalogue.from_config(catalogue)
    today = overrides.pop("today", CatalogueConfig.today)
    render_terminal = overrides.pop("render_terminal", False)
    if overrides:
        valid = sorted({k for cls in (SceneConfig, GraspCriteria, CellConfig) for k in (f.name for f in fields(cls))})
        valid += ["catalogue", "render_terminal", "today"]
        raise ValueError(f"unknown env option(s) {sorted(overrides)}; valid options: {', '.join(sorted(valid))}")
    cell = parts["cell"]
    if "randomization" in cell:
        cell["randomization"] = RandomizationConfig.from_any(cell["randomization"])
    if "faults" in cell:
        cell["faults"] = FaultsConfig.from_any(cell["faults"])
    return PharmacyPickEnv(
        scene=make_scene(scene, **parts["scene"]),
        robot=robot,
        seed=seed,
        catalogue=catalogue,
        criteria=GraspCriteria(**parts["criteria"]),
        cell=CellConfig(**cell),
        today=today,
        render_terminal=render_terminal,
    )
