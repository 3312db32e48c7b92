"""Camera calibration of a cell with a ChArUco board, as an installer does it: the camera pose perception uses is
estimated, not handed over.

:class:`CalibrationRig` renders a ChArUco board (OpenCV's aruco module makes the board image; MuJoCo renders it as a
textured plate) through the cell's own camera, at several poses a fixture or the robot holds it in (:data:`VIEWS`:
flat on the table at the fixture, tilted and raised a little, then raised to 30% and 45% of the way up to the
camera). It then

1. detects the board's corners (``cv2.aruco.CharucoDetector``) in every view and refines them with
   ``cv2.cornerSubPix``: OpenCV 4.12's ChArUco corners lie ~0.5 px down and right of the true corner (measured on
   the board's own image, pixel centres at integers), which tilted every calibration by ~0.03 deg about two axes;
2. fits the focal length and T_world_cam in one ``cv2.calibrateCamera`` on every detected corner at once, in world
   coordinates (the board poses the fixture gives: the views' different heights pin the focal length against the
   camera's distance); principal point fixed at the image centre, no lens distortion (the simulated camera is an
   ideal pinhole, and neither is randomized);
3. reports the reprojection error and the error against the simulator's true camera (mm, degrees, focal %).

The board truly lies ``fixture`` (m) away from where the fixture says (``calibration_fixture_mm``): that offset is
the calibration's position error floor (the fitted camera moves with it), corner detection on a noisy render the
rest. The calibration renders at 2x the working resolution (a real camera's full-resolution stream) in a separate
small model (table, board, the cell's lights and camera), so the task's compiled model is never touched.
:class:`Method` holds the levers issue 35 measured (``python -m pharmapick.bench calibration``); its defaults are the
calibration every cell gets.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np

from pharmapick.sim.camera import OverheadCamera
from pharmapick.sim.randomization import CellDraw, Randomizer
from pharmapick.sim.state import TableGeometry

__all__ = ["BOARD", "VIEWS", "Calibration", "CalibrationRig", "Method", "refine_corners", "rotation_error_deg"]

BOARD = {"squares": (9, 7), "square_m": 0.03, "marker_m": 0.022, "dictionary": "DICT_4X4_50"}
"""The ChArUco board: 9 x 7 squares of 30 mm (0.27 x 0.21 m), 22 mm markers."""
DESIGN_HEIGHT_M = 0.70
"""The camera height above the table (m) :data:`VIEWS` are written for: the default cell's."""
VIEWS = (  # board pose per view: (x, y, z above the table, roll, pitch, yaw) in m and degrees
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.02, 0.0, 0.06, 18.0, 0.0, 5.0),
    (-0.02, 0.0, 0.06, -18.0, 0.0, -5.0),
    (0.0, 0.02, 0.06, 0.0, 18.0, 10.0),
    (0.0, 0.0, 0.21, 0.0, 0.0, 15.0),
    (0.0, 0.0, 0.315, 8.0, -8.0, -20.0),
)
"""The board's poses for a camera :data:`DESIGN_HEIGHT_M` above the table; a cell whose camera is mounted higher
or lower holds the board where the same part of its view is (x, y, z scaled by its height / 0.70: the tote's
1.05 m raises the last view to 0.47 m). The last two (30% and 45% of the way up to the camera) are what pins the
focal length; the board need not be whole in view (the default cell sees ~0.24 m of it at the last)."""
LEGACY_VIEWS = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (0.02, 0.0, 0.06, 18.0, 0.0, 5.0),
    (-0.02, 0.0, 0.06, -18.0, 0.0, -5.0),
    (0.0, 0.02, 0.06, 0.0, 18.0, 10.0),
    (0.0, -0.02, 0.06, 0.0, -18.0, -10.0),
    (0.0, 0.0, 0.10, 10.0, 10.0, 30.0),
)
"""The six views before issue 35 (in m, the same for every camera height): at most 0.10 m above the table."""
SCALE = 2
"""The calibration renders at this multiple of the working resolution."""
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.001)


@dataclass(frozen=True)
class Method:
    """How a rig calibrates: the levers issue 35 measured; the defaults are what every cell gets."""

    views: str = "raised"
    """raised (:data:`VIEWS`, scaled to the camera's height) | legacy (:data:`LEGACY_VIEWS`, not scaled)."""
    subpix: int = 2
    """``cv2.cornerSubPix`` half-window (px) on the detected corners; 0: the detector's corners as they come."""
    fit: str = "joint"
    """joint: focal length and pose in one fit to every corner in world coordinates | per_view: the focal length
    from ``cv2.calibrateCamera`` on the views' board frames (each view's pose free), then the pose by solvePnP."""
    scale: int = SCALE
    """The calibration renders at this multiple of the working resolution."""

    def __post_init__(self) -> None:
        if self.views not in ("raised", "legacy") or self.fit not in ("joint", "per_view"):
            raise ValueError(f"calibration method: views raised|legacy, fit joint|per_view (got {self})")
        if self.subpix < 0 or self.scale < 1:
            raise ValueError(f"calibration method: subpix >= 0 and scale >= 1 (got {self})")


def _board() -> cv2.aruco.CharucoBoard:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, BOARD["dictionary"]))
    return cv2.aruco.CharucoBoard(BOARD["squares"], BOARD["square_m"], BOARD["marker_m"], d)


def refine_corners(gray: np.ndarray, corners: np.ndarray, half_window: int = 2) -> np.ndarray:
    """ChArUco corners (``CharucoDetector.detectBoard``'s, [N, 1, 2] float32) refined by ``cv2.cornerSubPix`` on
    ``gray`` within +-``half_window`` px. OpenCV 4.12's detector puts each corner ~0.5 px right of and below the
    true one (pixel centres at integers, as cornerSubPix and the camera model); refined, <0.01 px on a sharp
    board image (tested)."""
    w = int(half_window)
    return cv2.cornerSubPix(gray, np.ascontiguousarray(corners, np.float32), (w, w), (-1, -1), _SUBPIX)


def rotation_error_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (degrees) of the rotation between two rotation matrices."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


@dataclass
class Calibration:
    """A camera calibration: the intrinsics at the calibrated resolution and T_world_cam (OpenCV camera frame)."""

    K: np.ndarray
    width: int
    height: int
    T_world_cam: np.ndarray
    reprojection_px: float = 0.0
    views: int = 0
    corners: int = 0
    error: dict = field(default_factory=dict)
    """Against the simulator's truth: position_mm, rotation_deg, focal_pct (absent for a loaded file)."""

    def intrinsics_for(self, width: int, height: int) -> np.ndarray:
        """K at another resolution of the same sensor (pixel centres at integers, as OpenCV)."""
        sx, sy = width / self.width, height / self.height
        K = np.array(self.K, dtype=float)
        return np.array(
            [
                [K[0, 0] * sx, 0.0, (K[0, 2] + 0.5) * sx - 0.5],
                [0.0, K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5],
                [0, 0, 1.0],
            ]
        )

    def to_json(self) -> dict:
        d = asdict(self)
        d["K"] = np.asarray(self.K).tolist()
        d["T_world_cam"] = np.asarray(self.T_world_cam).tolist()
        return d

    def save(self, path: str | os.PathLike) -> Path:
        """Write the calibration JSON whole (a temporary file renamed into place)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=2) + "\n")
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Calibration:
        """Read a calibration JSON; a missing or malformed file is a one-line ValueError."""
        try:
            d = json.loads(Path(path).read_text())
            K = np.asarray(d["K"], dtype=float).reshape(3, 3)
            T = np.asarray(d["T_world_cam"], dtype=float).reshape(4, 4)
            w, h = int(d["width"]), int(d["height"])
        except FileNotFoundError:
            raise ValueError(f"calibration file {path} not found (write one: python -m pharmapick.calibrate)") from None
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(
                f"calibration file {path} is not a calibration JSON ({type(err).__name__}: {err})"
            ) from None
        if not (np.isfinite(K).all() and np.isfinite(T).all() and K[0, 0] > 0 and w > 0 and h > 0):
            raise ValueError(f"calibration file {path}: K, T_world_cam, width and height must be finite and positive")
        return cls(K, w, h, T, float(d.get("reprojection_px", 0.0)), int(d.get("views", 0)), int(d.get("corners", 0)))


def _model_xml(texture: str, table_pos, table_half, table_rgba, cam_pos, cam_quat, fovy, W, H) -> str:
    bx, by = BOARD["squares"][0] * BOARD["square_m"] / 2, BOARD["squares"][1] * BOARD["square_m"] / 2
    v = " ".join
    return f"""
<mujoco>
  <visual><global offwidth="{W}" offheight="{H}"/><quality offsamples="0"/></visual>
  <asset>
    <texture name="board" type="2d" file="{texture}"/>
    <material name="board" texture="board" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <light name="main" directional="true" pos="1 1 1.5" dir="-0.19245 -0.19245 -0.96225"/>
    <camera name="overhead" pos="{v(map(str, cam_pos))}" quat="{v(map(str, cam_quat))}" fovy="{fovy}"/>
    <geom name="table" type="box" pos="{v(map(str, table_pos))}" size="{v(map(str, table_half))}"
          rgba="{v(map(str, table_rgba))}" group="1"/>
    <body name="board" mocap="true">
      <geom name="board" type="plane" size="{bx} {by} 0.001" material="board" group="1"/>
    </body>
  </worldbody>
</mujoco>"""


def _quat_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.radians([roll, pitch, yaw]), "xyz")
    return q


def _rot(q: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def _board_to_plate(obj: np.ndarray) -> np.ndarray:
    """Board coordinates (OpenCV: origin at the board image's top-left, x right, y down) -> the plate geom's frame
    (centre origin, x right, y up as MuJoCo maps a 2-d texture onto a plane)."""
    bx, by = BOARD["squares"][0] * BOARD["square_m"] / 2, BOARD["squares"][1] * BOARD["square_m"] / 2
    p = np.asarray(obj, dtype=float).reshape(-1, 3)
    return np.stack([p[:, 0] - bx, by - p[:, 1], np.zeros(len(p))], axis=1)


class CalibrationRig:
    """The calibration scene of one task (table, board on a mocap body, a camera and a light), built once; each
    :meth:`calibrate` points its camera and light as the cell's and renders the views (~0.15-0.3 s a cell).
    ``camera_above``: the camera's design height above the table (m), where :data:`VIEWS` are scaled to (None: the
    height the camera is mounted at); ``method``: the levers (:class:`Method`; its defaults are the shipped ones)."""

    def __init__(
        self,
        width: int,
        height: int,
        table: TableGeometry,
        camera_above: float | None = None,
        method: Method | None = None,
    ):
        self.table = table
        self.camera_above = camera_above
        self.method = method if method is not None else Method()
        self.W, self.H = width * self.method.scale, height * self.method.scale
        self.board = _board()
        sq = BOARD["squares"]
        img = self.board.generateImage((sq[0] * 80, sq[1] * 80), marginSize=0, borderBits=1)
        half = (table.full_size[0] / 2, table.full_size[1] / 2, table.full_size[2] / 2)
        table_pos = (table.offset[0], table.offset[1], table.top_z - half[2])
        with tempfile.TemporaryDirectory(prefix="pharmapick_calib_") as tmp:
            tex = os.path.join(tmp, "board.png")
            cv2.imwrite(tex, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
            xml = _model_xml(
                tex, table_pos, half, (0.3, 0.32, 0.35, 1.0), (0, 0, 1.5), (1, 0, 0, 0), 35.0, self.W, self.H
            )
            self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.camera = OverheadCamera(self.model, "overhead", self.W, self.H)
        self.detector = cv2.aruco.CharucoDetector(self.board)

    def close(self) -> None:
        self.camera.close()

    def views(self, camera_above: float) -> tuple[tuple[float, ...], ...]:
        """The board's poses (x, y, z above the table in m; roll, pitch, yaw in degrees) for a camera
        ``camera_above`` (m) over the table (:data:`VIEWS` scaled to it; :data:`LEGACY_VIEWS` as they are)."""
        if self.method.views == "legacy":
            return LEGACY_VIEWS
        k = camera_above / DESIGN_HEIGHT_M
        return tuple((x * k, y * k, z * k, roll, pitch, yaw) for x, y, z, roll, pitch, yaw in VIEWS)

    def calibrate(
        self,
        m: mujoco.MjModel,
        rz: Randomizer | None = None,
        cell: CellDraw | None = None,
        fixture: np.ndarray | None = None,
        sensor=None,
        knock: np.ndarray | None = None,
        mount_quat: np.ndarray | None = None,
    ) -> Calibration:
        """Calibrate the overhead camera of cell model ``m`` as it is mounted now (``rz``, ``cell``: the cell's
        mounting error and field of view; no pick's vibration). ``fixture``: the board's true offset (m) from where
        its fixture says; ``sensor``: a function (rgb) -> rgb applied to each render (the camera's noise);
        ``mount_quat``: the camera's orientation as installed (None: the model's, or the cell's mounting);
        ``knock``: a turn of the camera since (a quaternion in its frame, :mod:`pharmapick.sim.faults`)."""
        cm, cd = self.model, self.data
        cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "overhead")
        if rz is not None and rz.remembered:
            cam_pos, cam_quat = rz.mounted_camera(cell)
        else:
            cam_pos, cam_quat = m.cam_pos[cam].copy(), m.cam_quat[cam].copy()
        if mount_quat is not None:
            cam_quat = np.array(mount_quat, dtype=float)
        if knock is not None:
            turned = np.zeros(4)
            mujoco.mju_mulQuat(turned, cam_quat, knock)
            cam_quat = turned
        cm.cam_pos[0], cm.cam_quat[0], cm.cam_fovy[0] = cam_pos, cam_quat, m.cam_fovy[cam]
        # The cell's fixtures at their nominal levels (an installer's lighting, not one pick's): a calibration
        # depends on the cell alone, so a resumed run is told what an uninterrupted one was.
        lights = rz.nominal_lights() if rz is not None and rz.remembered else None
        if lights is None:
            lights = (m.light_diffuse[0].copy(), m.vis.headlight.ambient.copy(), m.vis.headlight.diffuse.copy())
        cm.light_dir[0] = m.light_dir[0]
        cm.light_diffuse[0], cm.vis.headlight.ambient[:], cm.vis.headlight.diffuse[:] = lights
        cm.light_specular[0] = 0.0
        cm.vis.headlight.specular[:] = 0.0
        fixture = np.zeros(3) if fixture is None else np.asarray(fixture, dtype=float)
        table = self.table
        above = self.camera_above if self.camera_above is not None else float(cam_pos[2] - table.top_z)
        views = self.views(above)
        obj_pts, img_pts, world_pts = [], [], []
        for x, y, z, roll, pitch, yaw in views:
            q = _quat_rpy(roll, pitch, yaw)
            nominal = np.array([table.offset[0] + x, table.offset[1] + y, table.top_z + z + 0.0005])
            cd.mocap_pos[0] = nominal + fixture
            cd.mocap_quat[0] = q
            mujoco.mj_forward(cm, cd)
            rgb, _, _ = self.camera.render(cd, segmentation=False, depth=False)
            if sensor is not None:
                rgb = sensor(rgb)
            gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            corners, ids, _, _ = self.detector.detectBoard(gray)
            if ids is None or len(ids) < 6:
                continue
            if self.method.subpix:
                corners = refine_corners(gray, corners, self.method.subpix)
            obj, im = self.board.matchImagePoints(corners, ids)
            plate = _board_to_plate(obj)
            obj_pts.append(plate.astype(np.float32))
            img_pts.append(im.reshape(-1, 2).astype(np.float32))
            world_pts.append(plate @ _rot(q).T + nominal)
        if len(obj_pts) < 3:
            raise RuntimeError(f"calibration: the board was found in {len(obj_pts)} of {len(views)} views (need 3)")
        truth_K, truth_T = self.camera.intrinsics, self.camera.extrinsics(cd)
        return _estimate(obj_pts, img_pts, world_pts, truth_K, truth_T, self.W, self.H, self.method.fit)


_FLAGS = (
    cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_FIX_PRINCIPAL_POINT
    | cv2.CALIB_FIX_ASPECT_RATIO
    | cv2.CALIB_ZERO_TANGENT_DIST
    | cv2.CALIB_FIX_K1
    | cv2.CALIB_FIX_K2
    | cv2.CALIB_FIX_K3
)


def _estimate(obj_pts, img_pts, world_pts, truth_K, truth_T, W, H, fit: str = "joint") -> Calibration:
    """K and T_world_cam from the detected corners (``img_pts``) of each view, in the board's frame (``obj_pts``)
    and in world coordinates (``world_pts``: where the fixture says it holds the board); see :class:`Method`."""
    K0 = truth_K.copy()
    K0[0, 0] = K0[1, 1] = 0.5 * H / np.tan(np.radians(35.0) / 2)  # the nominal lens: the datasheet's focal length
    wp = np.concatenate(world_pts).astype(np.float64)
    ip = np.concatenate(img_pts).astype(np.float64)
    if fit == "joint":
        # One view of a non-planar target: the corners of every view in world coordinates, about their centroid
        # (conditioning); the focal length and the pose in one least-squares fit.
        centre = wp.mean(axis=0)
        _, K, _, rvecs, tvecs = cv2.calibrateCamera(
            [(wp - centre).astype(np.float32)], [ip.astype(np.float32)], (W, H), K0, np.zeros(5), flags=_FLAGS
        )
        rvec = rvecs[0]
        R_cw, _ = cv2.Rodrigues(rvec)
        tvec = tvecs[0].reshape(3, 1) - R_cw @ centre.reshape(3, 1)
    else:
        _, K, _, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (W, H), K0, np.zeros(5), flags=_FLAGS)
        ok, rvec, tvec = cv2.solvePnP(wp, ip, K, None, flags=cv2.SOLVEPNP_SQPNP)
        ok, rvec, tvec = cv2.solvePnP(wp, ip, K, None, rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    proj, _ = cv2.projectPoints(wp, rvec, tvec, K, None)
    reproj = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - ip) ** 2, axis=1))))
    R_cw, _ = cv2.Rodrigues(rvec)
    T = np.eye(4)
    T[:3, :3] = R_cw.T
    T[:3, 3] = (-R_cw.T @ tvec).ravel()
    error = {
        "position_mm": float(np.linalg.norm(T[:3, 3] - truth_T[:3, 3]) * 1000),
        "rotation_deg": rotation_error_deg(T[:3, :3], truth_T[:3, :3]),
        "focal_pct": float(abs(K[0, 0] / truth_K[0, 0] - 1) * 100),
    }
    return Calibration(K, W, H, T, reproj, len(obj_pts), len(ip), error)
