"""What the cell's overhead camera sees and what perception is told of it: the picture, the told camera (the
cell's calibration), and the judge's view of it (which packs of the requested drug show a face the cup can seal on,
whose code shows).

The occlusion check and code visibility read the clean render and the true camera, so every detector gets the same
verdict; rgb and depth are what the randomized sensors give (:meth:`~pharmapick.sim.randomization.Randomizer.sense`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace

import cv2
import mujoco
import numpy as np

from pharmapick.sim.calibration import Calibration, CalibrationRig, Method, rotation_error_deg
from pharmapick.sim.camera import _MJ_TO_CV, OverheadCamera, geometric_segmentation, world_points
from pharmapick.sim.cell.model import CellModel
from pharmapick.sim.cell.placement import ScenePlacement
from pharmapick.sim.cell.seeds import EpisodeSeeds
from pharmapick.sim.cup import max_lean_deg
from pharmapick.sim.faults import FRAME_RETAKES, KNOCK_DETECT_DEG, FaultLog, frame_problem, table_tilt_deg
from pharmapick.sim.randomization import rotvec_quat

TOP_FACE_TOL_M = 0.004
"""A pixel shows a box's top face when the point it sees lies within this of the face's plane (m): the box face
that looks most upward, level or inclined (a pack resting on a neighbour's edge)."""
CODE_WINDOW_MAX = 1024
"""The largest code-camera window one read renders (pixels per side)."""
_LOG = logging.getLogger("pharmapick.calibration")

_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)


def image_regions(pos, rot, half, K, T, shape, pad: int = 2) -> np.ndarray:
    """[N, 4] (v0, v1, u0, u1): the image rows and columns each box (centre ``pos`` [N, 3], rotation [N, 3, 3], half
    size [N, 3]) projects into through camera (K, T_world_cam), ``pad`` pixels wider, clipped to the image."""
    H, W = shape
    corners = pos[:, None, :] + np.einsum("nij,nkj->nki", rot, _CORNERS[None] * half[:, None, :])
    cam = (corners - T[:3, 3]) @ T[:3, :3]  # [N, 8, 3]
    uv = cam[..., :2] / np.maximum(cam[..., 2:], 1e-6) * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
    lo = np.floor(uv.min(1)).astype(int) - pad  # [N, 2] (u, v)
    hi = np.ceil(uv.max(1)).astype(int) + pad + 1
    return np.stack(
        [np.maximum(lo[:, 1], 0), np.minimum(hi[:, 1], H), np.maximum(lo[:, 0], 0), np.minimum(hi[:, 0], W)], axis=1
    )


class Sensing:
    """The overhead camera of one cell: its pictures, its calibration, and what the last picture shows."""

    def __init__(
        self, model: CellModel, seeds: EpisodeSeeds, placement: ScenePlacement, pad_span: Callable[[], float]
    ) -> None:
        """``model`` holds the cell's config and pick state; ``pad_span``: the cup's pad radius now (m)."""
        self.model, self.seeds, self.placement = model, seeds, placement
        self.cfg, self.pick = model.cfg, model.pick
        self.width, self.height = int(self.cfg.camera_width), int(self.cfg.camera_height)
        self.segmentation = self.cfg.segmentation
        self._pad_span = pad_span
        self.camera: OverheadCamera | None = None
        """The overhead camera's renderer (made at the first picture)."""
        self.calibration: Calibration | None = None
        """The calibration perception was last told (``calibration`` other than truth), with its error."""
        self.told_error = (0.0, 0.0)
        """How far the camera perception was last told lies from the true one: (mm, degrees)."""
        self._calibrations: dict = {}
        self.calibration_method = Method()
        """The levers ``calibration: estimate`` calibrates each cell with (the shipped ones; ``bench calibration
        --pictures`` sets others)."""
        self._rigs: dict[Method, CalibrationRig] = {}  # one per calibration method (the shipped one alone in a run)
        self._capture: dict | None = None
        self._capture_settle = -1
        self._faces: dict[int, np.ndarray] = {}
        self.faults = FaultLog()
        """This attempt's faults (the task's): the frames' faults are drawn there, what the camera checks noticed
        is written there."""
        self.frame_verdict = ""
        """What was wrong with the last picture after every retake (a frame fault's or ``camera_knocked``'s reason:
        the attempt is not made), empty when the picture is good."""
        self._frame_id = 0  # the camera's frame counter
        self._last_frame: dict | None = None  # the last frame the camera handed over
        self._last_id = 0  # the frame number of the last frame the cell accepted
        self.knock: np.ndarray | None = None
        """The camera's knock as it stands (a quaternion in the camera's frame; None: never knocked): the simulator's
        state of the physical camera (what renders), never read by the cell's checks."""
        self._unknocked: np.ndarray | None = None  # the camera's orientation without the knock
        self._written: np.ndarray | None = None  # the knocked orientation written into the model
        self.recalibration: Calibration | None = None
        """The calibration the cell made after it noticed its camera moved (this seed's cell; None: none)."""

    def renderer(self) -> OverheadCamera:
        """The overhead camera's renderer (made now if not yet)."""
        if self.camera is None:
            window = CODE_WINDOW_MAX if self.model.codes else 0
            self.camera = OverheadCamera(self.model.m, "overhead", self.width, self.height, window_max=window)
        return self.camera

    @property
    def last_capture(self) -> dict | None:
        """The last picture's clean render (rgb, depth, segmentation, true K and T); None since the scene settled."""
        return self._capture if self._capture_settle == self.placement.settles else None

    def capture(self) -> dict:
        """The overhead picture: rgb, depth (m, 0 = invalid), segmentation (slot + 1, 0 = background), the
        intrinsics K and extrinsics T_world_cam that perception is told (see :meth:`told_camera`), and the true ones
        (``true_intrinsics``, ``true_extrinsics``: ground truth, for metrics).

        Under randomization rgb and depth are what the camera's sensors give (:meth:`Randomizer.sense`); the
        segmentation and :meth:`target_occluded` read the clean render and the true camera.
        """
        d, pick = self.model.d, self.pick
        camera = self.renderer()
        rgb, depth, geom_ids = camera.render(d, self.segmentation == "render")
        K, T = camera.intrinsics, camera.extrinsics(d)
        if self.segmentation == "render":
            seg = self.model.geom_slot[geom_ids]
        elif self.segmentation == "geometric":
            rot = d.xmat[pick.box_body].reshape(-1, 3, 3)
            seg = geometric_segmentation(depth, K, T, d.xpos[pick.box_body], rot, pick.slot_size / 2, pick.table.top_z)
        else:
            seg = np.zeros(depth.shape, np.int64)
        self._capture = {"rgb": rgb, "depth": depth, "segmentation": seg, "intrinsics": K, "extrinsics": T}
        self._capture_settle = self.placement.settles
        out = dict(self._capture, true_intrinsics=K, true_extrinsics=T)
        rz, draw = self.placement.randomizer, self.placement.pick_draw
        if rz is not None and draw is not None:
            out["rgb"], out["depth"] = rz.sense(rgb, depth, draw)
        out["intrinsics"], out["extrinsics"] = self.told_camera(K, T)
        out = self._checked(out)
        told = out["extrinsics"]
        self.told_error = (
            float(np.linalg.norm(told[:3, 3] - T[:3, 3]) * 1000.0),
            rotation_error_deg(told[:3, :3], T[:3, :3]),
        )
        return out

    # ----------------------------------------------------------------------------------------- faults
    def new_attempt(self, faults: FaultLog) -> None:
        """Take the next attempt's faults; a knock drawn for it turns the camera now (and it stays turned)."""
        self.faults, self.frame_verdict = faults, ""
        m, cam = self.model.m, self._cam_id()
        if self._written is not None and np.array_equal(m.cam_quat[cam], self._written):
            m.cam_quat[cam] = self._unknocked  # nobody re-mounted it since: take the knock off to re-apply it
        self._unknocked, self._written = m.cam_quat[cam].copy(), None
        if faults.draw.knock is not None:
            q = rotvec_quat(faults.draw.knock)
            if self.knock is not None:
                mujoco.mju_mulQuat(q, self.knock, q.copy())
            self.knock = q
            faults.injected.add("camera_knocked")
        if self.knock is not None:
            q = np.zeros(4)
            mujoco.mju_mulQuat(q, self._unknocked, self.knock)
            m.cam_quat[cam] = q
            self._written = q.copy()
            mujoco.mj_forward(m, self.model.d)

    def new_cell(self) -> None:
        """A new seed is another cell: its camera was never knocked, nor recalibrated."""
        m, cam = self.model.m, self._cam_id()
        if self._written is not None and np.array_equal(m.cam_quat[cam], self._written):
            m.cam_quat[cam] = self._unknocked
        self.knock = self._written = self.recalibration = None

    def _cam_id(self) -> int:
        return mujoco.mj_name2id(self.model.m, mujoco.mjtObj.mjOBJ_CAMERA, "overhead")

    def _deliver(self, good: dict) -> dict | None:
        """The frame the camera hands over: ``good``, or what this attempt's next frame fault makes of it."""
        kind = self.faults.draw.frames.pop(0) if self.faults.draw.frames else ""
        if kind:
            self.faults.injected.add(kind)
        if kind == "frame_dropped":
            return None
        if kind == "frame_frozen":
            return self._last_frame
        self._frame_id += 1
        frame = dict(good, frame_id=self._frame_id)
        if kind == "depth_dropout":
            depth = frame["depth"].copy()
            lo, hi = self.faults.draw.depth_rows
            depth[int(lo * depth.shape[0]) : int(np.ceil(hi * depth.shape[0]))] = 0.0
            frame["depth"] = depth
        self._last_frame = frame
        return frame

    def _checked(self, good: dict) -> dict:
        """The picture the cell accepts: each frame checked (:func:`~pharmapick.sim.faults.frame_problem`), retaken
        up to :data:`~pharmapick.sim.faults.FRAME_RETAKES` times (the scene is still: a retake renders what the first
        take did), and its table plane checked against the calibration (:meth:`_check_camera`). A picture still bad
        sets :attr:`frame_verdict` (the attempt is not made) and is handed on as it came (a dropped one all zeros)."""
        if not self.cfg.faults.active:  # no faults modelled: the cell of before, no checks
            frame = self._deliver(good)
            self._last_id = int(frame["frame_id"])
            return frame
        problem = ""
        for _ in range(1 + FRAME_RETAKES):
            frame = self._deliver(good)
            problem = frame_problem(frame, self._last_id)
            if problem:
                self.faults.detected.add(problem)
                continue
            self._last_id = int(frame["frame_id"])
            return self._check_camera(frame)
        self.frame_verdict = problem
        if frame is None:
            frame = dict(good, rgb=np.zeros_like(good["rgb"]), depth=np.zeros_like(good["depth"]), frame_id=-1)
        return dict(frame)

    def _check_camera(self, frame: dict) -> dict:
        """The table plane fitted through the told camera; tilted by more than
        :data:`~pharmapick.sim.faults.KNOCK_DETECT_DEG`, the camera moved: recalibrate (the ChArUco rig, the camera as
        it is now) and tell perception the new calibration. A failed recalibration sets :attr:`frame_verdict`."""
        tilt = table_tilt_deg(frame["depth"], frame["intrinsics"], frame["extrinsics"], self.pick.table.top_z)
        if tilt <= KNOCK_DETECT_DEG:
            return frame
        self.faults.detected.add("camera_knocked")
        try:
            self.recalibration = self.estimate_calibration(self.calibration_method, recalibrate=True)
        except RuntimeError:
            self.frame_verdict = "camera_knocked"
            return frame
        K, T = frame["true_intrinsics"], frame["true_extrinsics"]
        frame["intrinsics"], frame["extrinsics"] = self.told_camera(K, T)
        return frame

    def told_camera(self, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The camera (K, T_world_cam) perception is told: the true one (``calibration: truth``), this cell's
        calibration (``estimate``: run once per cell, :class:`~pharmapick.sim.calibration.CalibrationRig`) or a
        calibration file's."""
        K, T = self._calibrated(K, T)
        rz, cell = self.placement.randomizer, self.placement.cell
        if rz is not None and cell is not None:
            T = rz.miscalibrate(T, cell)
        return K, T

    def _calibrated(self, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.recalibration is not None:  # the cell's calibration since its camera moved
            self.calibration = self.recalibration
            return self.recalibration.intrinsics_for(self.width, self.height), self.recalibration.T_world_cam.copy()
        mode = self.cfg.randomization.calibration
        if mode == "truth":
            if self.knock is not None:  # the camera as it was: what the cell still believes
                Rk = np.zeros(9)
                mujoco.mju_quat2Mat(Rk, self.knock)
                T = T.copy()
                T[:3, :3] = T[:3, :3] @ _MJ_TO_CV.T @ Rk.reshape(3, 3).T @ _MJ_TO_CV
            return K, T
        seed = self.seeds.base_seed
        key = seed if mode == "estimate" else mode
        if key not in self._calibrations:
            calib = self._estimate() if mode == "estimate" else Calibration.load(mode)
            if len(self._calibrations) > 1024:
                self._calibrations.clear()
            self._calibrations[key] = calib
            if calib.error:
                e = calib.error
                first = len(self._calibrations) == 1  # the task's own cell at INFO; an evaluation's many at DEBUG
                _LOG.log(
                    logging.INFO if first else logging.DEBUG,
                    "calibrated cell %d: %d views, %d corners, reprojection %.3f px; error %.2f mm, %.3f deg, focal %.2f%%",  # noqa: E501
                    seed,
                    calib.views,
                    calib.corners,
                    calib.reprojection_px,
                    e["position_mm"],
                    e["rotation_deg"],
                    e["focal_pct"],
                )
        calib = self._calibrations[key]
        self.calibration = calib
        return calib.intrinsics_for(self.width, self.height), calib.T_world_cam.copy()

    def _estimate(self) -> Calibration:
        """This cell's ChArUco calibration, the board in the cell's fixture, through the camera's noise."""
        return self.estimate_calibration(self.calibration_method)

    def estimate_calibration(self, method: Method | None = None, recalibrate: bool = False) -> Calibration:
        """This cell's ChArUco calibration estimated now, uncached (what ``calibration: estimate`` runs once at the
        cell's first picture): the board in the cell's fixture, through the camera's noise, the rig's views scaled
        to the camera's design height (``camera_above_table``). ``method``: other levers
        (:class:`~pharmapick.sim.calibration.Method`; ``python -m pharmapick.bench calibration`` compares them);
        ``recalibrate``: the camera as it is now, knocked (else as it was installed)."""
        method = method if method is not None else Method()
        rig = self._rigs.get(method)
        if rig is None:
            above = float(self.cfg.camera_above_table)
            rig = self._rigs[method] = CalibrationRig(self.width, self.height, self.pick.table, above, method)
        rz, cell, draw = self.placement.randomizer, self.placement.cell, self.placement.pick_draw
        fixture = cell.fixture if cell is not None else np.zeros(3)
        sensor = None
        if rz is not None and draw is not None:
            # The camera's noise on the calibration views, from the cell's stream (no pick's exposure).
            rng = self.seeds.cell_generator("calibration_sensor")
            draw = replace(draw, exposure=1.0, white_balance=np.ones(3))
            sensor = lambda rgb: rz.sense_rgb(rgb, draw, rng)  # noqa: E731
        knock = self.knock if recalibrate else None
        mount = None if rz is not None and rz.remembered else self._unknocked if self._written is not None else None
        return rig.calibrate(self.model.m, rz, cell, fixture, sensor, knock=knock, mount_quat=mount)

    def target_occluded(self) -> bool:
        """True when, in the last picture, no box of the requested drug shows a spot of its top face where the
        cup's five pads all land (the requested pack is covered, or only a sliver or a side of it shows).

        Judged from the rendered (or geometric) segmentation and the true box poses (each top face on its plane,
        :meth:`_top_face`), so every detector gets the same verdict; a spot fits when the top-face pixels around it
        reach the cup's pad circle in every direction.
        """
        return not self.pickable_slots(first=True)

    def pickable_slots(self, first: bool = False) -> list[int]:
        """The slots of the requested drug whose top face, in the last picture, shows a spot where the cup's five pads
        all land (``first``: stop at the first one). See :meth:`target_occluded`."""
        cap = self.last_capture
        cap = cap if cap is not None else self.capture()
        targets = np.flatnonzero(np.array(self.pick.slot_drugs) == self.pick.target_drug)
        found = []
        self._faces = {}  # the requested drug's visible top faces in this picture (FEFO's code visibility)
        for slot in targets:
            face, fits, _ = self._face_spot(int(slot), cap)
            if face is None:
                continue
            self._faces[int(slot)] = face
            if fits:
                found.append(int(slot))
                if first:
                    break
        return found

    def requested_slot_at(self, u: float, v: float) -> int | None:
        """The requested drug's pack whose visible top face (as :meth:`pickable_slots` last judged it, every pack of
        the drug) holds pixel (``u``, ``v``); None: none does (perception chose a pack of another drug, or a pixel
        off the faces)."""
        for slot, face in self._faces.items():
            h, w = face.shape
            if 0 <= int(v) < h and 0 <= int(u) < w and face[int(v), int(u)]:
                return int(slot)
        return None

    def grasp_on_face(self, slot: int) -> np.ndarray | None:
        """The cup's pose (x, y, z, yaw) on pack ``slot``'s visible top face in the last picture, where its pads all
        land nearest the face's centroid; None where the face does not take the cup (covered, too small, leaning
        past the seal). Judged as :meth:`pickable_slots` judges (the clean depth and the true poses): the cell's own
        move of a covering pack (:mod:`~pharmapick.sim.cell.clearing`), not a policy's grasp."""
        cap = self.last_capture if self.last_capture is not None else self.capture()
        face, fits, spot = self._face_spot(int(slot), cap)
        if not fits:
            return None
        v, u = spot
        point = world_points(cap["depth"], cap["intrinsics"], cap["extrinsics"], np.array([v]), np.array([u]))[0]
        yaw = float(self.model.box_yaws()[slot])
        return np.array([point[0], point[1], point[2], yaw])

    def _face_spot(self, slot: int, cap: dict) -> tuple[np.ndarray | None, bool, tuple[int, int]]:
        """Slot's visible top face in picture ``cap`` ([H, W] bool, None: none shows), whether the cup's pads all
        land on it somewhere, and the pixel (v, u) where they land nearest the face's centroid."""
        depth, K, T = cap["depth"], cap["intrinsics"], cap["extrinsics"]
        if self.segmentation == "none":
            face = self._segmented_face(slot, depth, K, T)
        else:
            face = cap["segmentation"] == slot + 1
        face = self._top_face(slot, face, depth, K, T)
        if not face.any():
            return None, False, (-1, -1)
        vs, us = np.nonzero(face)
        v0, v1, u0, u1 = vs.min(), vs.max() + 1, us.min(), us.max() + 1
        patch = np.pad(face[v0:v1, u0:u1].astype(np.uint8), 1)  # a border so the image edge counts as an edge
        inside = cv2.distanceTransform(patch, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        need = self._pad_span() * K[0, 0] / float(np.median(depth[face]))
        fits = float(inside.max()) >= need
        # Where the pads land, the spot nearest the face's centroid (a pack's mass lies under it); else the deepest.
        cv, cu = np.nonzero(inside >= need) if fits else np.unravel_index([int(np.argmax(inside))], inside.shape)
        k = int(np.argmin((cv - vs.mean() + v0 - 1) ** 2 + (cu - us.mean() + u0 - 1) ** 2))
        pv, pu = cv[k], cu[k]
        return face, fits, (int(pv) - 1 + int(v0), int(pu) - 1 + int(u0))

    def _top_face(self, slot: int, seen: np.ndarray, depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
        """The pixels of ``seen`` ([H, W] bool: where slot's pack is what the camera sees) on its top face: the box
        face that looks most upward, judged on its plane, so a pack lying inclined on a neighbour's edge shows its
        whole face and not the sliver near its highest corner. None when that face leans more than the cup can
        seal on (:func:`~pharmapick.sim.cup.max_lean_deg`: the seal's tolerance and the bellows' tilt; a pack on
        its edge)."""
        d, m = self.model.d, self.model.m
        body = self.pick.box_body[slot]
        R = d.xmat[body].reshape(3, 3)
        axis = int(np.argmax(np.abs(R[2])))
        normal = np.sign(R[2, axis]) * R[:, axis]
        if normal[2] <= np.cos(np.radians(max_lean_deg(self.pick.criteria.bellows_deg))) or not seen.any():
            return np.zeros_like(seen)
        half = m.geom_size[self.model.box_geoms[slot]["col"]]
        vs, us = np.nonzero(seen)
        above = (world_points(depth, K, T, vs, us) - d.xpos[body]) @ normal - half[axis]
        on = np.abs(above) < TOP_FACE_TOL_M
        face = np.zeros_like(seen)
        face[vs[on], us[on]] = True
        return face

    def code_shows(self, slot: int, share: float = 0.95) -> bool:
        """Whether at least ``share`` of slot's top code patch lies on its visible top face in the last picture (from
        the patch's true pose now: call it before the attempt moves anything; :meth:`pickable_slots` found the
        face), facing the camera within 60 degrees (a pack standing on its side shows its code edge-on)."""
        face = self._faces.get(int(slot))
        cap = self.last_capture
        if face is None or cap is None:
            return False
        d, m = self.model.d, self.model.m
        g = self.model.box_geoms[slot]["code_top"]
        hx, hy, _ = m.geom_size[g]
        R = d.geom_xmat[g].reshape(3, 3)
        to_camera = cap["extrinsics"][:3, 3] - d.geom_xpos[g]
        if R[:, 2] @ to_camera < 0.5 * np.linalg.norm(to_camera):
            return False  # the patch faces away or is seen edge-on (more than 60 degrees off): no camera above reads it
        corners = (
            d.geom_xpos[g]
            + np.array([[sx * hx, sy * hy, 0.0] for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]) @ R.T
        )
        K, T = cap["intrinsics"], cap["extrinsics"]
        cam = (corners - T[:3, 3]) @ T[:3, :3]
        uv = cam[:, :2] / cam[:, 2:] * K[[0, 1], [0, 1]] + K[[0, 1], [2, 2]]
        patch = np.zeros(face.shape, np.uint8)
        cv2.fillConvexPoly(patch, np.round(uv * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
        area = int(patch.sum())
        return area > 0 and int((patch.astype(bool) & face).sum()) >= share * area

    def _segmented_face(self, slot: int, depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
        """The pixels in which box ``slot`` is what the camera sees ([H, W] bool), segmented geometrically only where
        it projects and against only the boxes that project there (the ones that can cover it)."""
        d, pick = self.model.d, self.pick
        pos, rot = d.xpos[pick.box_body], d.xmat[pick.box_body].reshape(-1, 3, 3)
        regions = image_regions(pos, rot, pick.slot_size / 2, K, T, depth.shape)
        v0, v1, u0, u1 = regions[slot]
        if v1 <= v0 or u1 <= u0:  # the box projects outside the picture: none of it is seen
            return np.zeros(depth.shape, bool)
        near = np.flatnonzero((regions[:, 0] < v1) & (regions[:, 1] > v0) & (regions[:, 2] < u1) & (regions[:, 3] > u0))
        sizes = pick.slot_size[near] / 2
        region = (v0, v1, u0, u1)
        seg = geometric_segmentation(depth, K, T, pos[near], rot[near], sizes, pick.table.top_z, region=region)
        return seg == int(np.flatnonzero(near == slot)[0]) + 1

    def close(self) -> None:
        """Free the renderers (the camera's and the calibration rig's)."""
        for rig in self._rigs.values():
            rig.close()
        self._rigs.clear()
        if self.camera is not None:
            self.camera.close()
            self.camera = None
