"""The overhead RGB-D camera: a lean MuJoCo offscreen renderer with intrinsics and extrinsics.

We render with MuJoCo's low-level API instead of robosuite's camera observables because one pass reads RGB and
depth together, shadows/reflections/skybox are off and only visual geoms (group 1) are drawn: the picture is
several times cheaper (see ENVIRONMENT.md). Conventions:

- images have their origin top-left (rows flipped from OpenGL's bottom-up order);
- depth is metric z-depth along the optical axis (metres);
- ``intrinsics`` is the pinhole K with the principal point at ((W-1)/2, (H-1)/2), i.e. OpenCV's
  integer-pixel-centre convention;
- ``extrinsics`` is T_world_cam for the OpenCV camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def _gl_context(width: int, height: int):
    """An offscreen GL context for the backend MUJOCO_GL names (egl by default, as robosuite forces)."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        from mujoco.egl import GLContext
    return GLContext(width, height)


# MuJoCo's camera looks along its -z with y up; OpenCV's looks along +z with y down.
_MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


class OverheadCamera:
    """Renders RGB, depth and instance segmentation from one fixed camera of a compiled model."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int = 256, height: int = 256):
        self.model = model
        self.width, self.height = int(width), int(height)
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam_id < 0:
            raise ValueError(f"camera {camera!r} not in the model")
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._gl = _gl_context(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.cam_id
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = 0
        self._opt.geomgroup[1] = 1  # visual geoms only
        self._opt.sitegroup[:] = 0
        self._pert = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.zeros((self.height, self.width), dtype=np.float32)
        self._closed = False

    def _update(self, data: mujoco.MjData, segment: bool) -> None:
        mujoco.mjv_updateScene(
            self.model, data, self._opt, self._pert, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = int(segment)
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = int(segment)

    def render(self, data: mujoco.MjData, segmentation: bool = True):
        """Return (rgb uint8 HxWx3, depth float32 HxW metres, geom ids int32 HxW or None), top-left origin."""
        self._gl.make_current()
        self._update(data, segment=False)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._rect, self._ctx)
        rgb = np.flipud(self._rgb).copy()
        extent = self.model.stat.extent
        near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
        depth = near / (1.0 - np.flipud(self._depth) * (1.0 - near / far))
        geom_ids = None
        if segmentation:
            self._update(data, segment=True)
            mujoco.mjr_render(self._rect, self._scene, self._ctx)
            mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)
            seg = np.flipud(self._rgb).astype(np.int32)
            segid = seg[..., 0] + (seg[..., 1] << 8) + (seg[..., 2] << 16) - 1
            lut = np.full(self._scene.ngeom + 1, -1, dtype=np.int32)
            for i in range(self._scene.ngeom):
                g = self._scene.geoms[i]
                if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                    lut[i] = g.objid
            segid = np.where((segid >= 0) & (segid < self._scene.ngeom), segid, self._scene.ngeom)
            geom_ids = lut[segid]
        return rgb, depth.astype(np.float32), geom_ids

    @property
    def intrinsics(self) -> np.ndarray:
        """Pinhole K (3x3) in pixels; MuJoCo's fovy is vertical and pixels are square."""
        fovy = np.deg2rad(self.model.cam_fovy[self.cam_id])
        f = 0.5 * self.height / np.tan(fovy / 2)
        return np.array([[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]])

    def extrinsics(self, data: mujoco.MjData) -> np.ndarray:
        """T_world_cam (4x4) for the OpenCV camera frame."""
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[self.cam_id].reshape(3, 3) @ _MJ_TO_CV
        T[:3, 3] = data.cam_xpos[self.cam_id]
        return T

    def close(self) -> None:
        """Free the GL context (call explicitly: GC order at exit is not reliable)."""
        if not self._closed:
            self._closed = True
            try:
                self._ctx.free()
            except Exception:
                pass
            try:
                self._gl.free()
            except Exception:
                pass
