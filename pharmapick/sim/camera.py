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

import atexit
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


def _close_ref(ref):
    def _close():
        cam = ref()
        if cam is not None:
            cam.close()

    return _close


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

    def __init__(self, model: mujoco.MjModel, camera: str, width: int = 256, height: int = 256, window_max: int = 0):
        self.model = model
        self.width, self.height = int(width), int(height)
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam_id < 0:
            raise ValueError(f"camera {camera!r} not in the model")
        # No multisampling: 4x MSAA quadruples the fill cost in software rendering for a barely visible gain.
        model.vis.quality.offsamples = 0
        # window_max: the largest picture render_view may draw (its offscreen buffer is made that big).
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width, window_max)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height, window_max)
        self.window_max = max(self.width, self.height, window_max)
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
        # Free the GL context before the EGL display goes away at interpreter exit (else noisy tracebacks).
        atexit.register(_close_ref(weakref.ref(self)))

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

    def render(self, data: mujoco.MjData, segmentation: bool = True, depth: bool = True):
        """Return (rgb uint8 HxWx3, depth float32 HxW metres or None, geom ids int32 HxW or None), top-left origin
        (``depth=False``: the colour picture alone, which reads back about half the pixels' worth)."""
        self._gl.make_current()
        self._update(data, segment=False)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._ctx)
        rgb = np.flipud(self._rgb).copy()
        metres = None
        if depth:
            extent = self.model.stat.extent
            near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
            metres = (near / (1.0 - np.flipud(self._depth) * (1.0 - near / far))).astype(np.float32)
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
        return rgb, metres, geom_ids

    def upload_texture(self, texture: int) -> None:
        """Send texture ``texture``'s data (written into the model after this context was made) to the GPU."""
        self._gl.make_current()
        mujoco.mjr_uploadTexture(self.model, self._ctx, texture)

    def render_view(
        self, data: mujoco.MjData, camera: int, width: int, height: int, only_body: int | None = None
    ) -> np.ndarray:
        """The colour picture (uint8 [height, width, 3], top-left origin) of model camera ``camera`` as its model
        settings stand (pose, field of view or sensor intrinsics: the caller sets them and runs ``mj_camlight``);
        ``only_body``: draw that body's geoms alone (a scanner looking at one pack against an empty background)."""
        if width > self.window_max or height > self.window_max:
            raise ValueError(f"a {width}x{height} view exceeds this camera's {self.window_max} px buffer")
        self._gl.make_current()
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = int(camera)
        mujoco.mjv_updateScene(self.model, data, self._opt, self._pert, cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        flags = self._scene.flags
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            flags[flag] = 0
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 0
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0
        if only_body is not None:
            body = self.model.geom_bodyid
            for i in range(self._scene.ngeom):
                g = self._scene.geoms[i]
                if g.objtype != mujoco.mjtObj.mjOBJ_GEOM or body[g.objid] != only_body:
                    g.rgba[3] = 0.0  # not drawn (fully transparent)
        rect = mujoco.MjrRect(0, 0, int(width), int(height))
        mujoco.mjr_render(rect, self._scene, self._ctx)
        rgb = np.zeros((int(height), int(width), 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
        return np.flipud(rgb).copy()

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


_RAYS: dict = {}


def _pixel_rays(K: np.ndarray, H: int, W: int) -> np.ndarray:
    """Camera-frame ray (z = 1) through every pixel centre, cached per intrinsics."""
    key = (H, W, *np.round(K.ravel(), 9))
    if key not in _RAYS:
        vv, uu = np.mgrid[0:H, 0:W]
        pix = np.stack([uu, vv, np.ones_like(uu)], axis=-1).astype(float)
        _RAYS.clear()
        _RAYS[key] = (pix @ np.linalg.inv(K).T).astype(np.float32)
    return _RAYS[key]


def surface_height(depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """World z (m) of the surface each pixel sees, [H, W]."""
    H, W = depth.shape
    up = _pixel_rays(K, H, W) @ T_world_cam[2, :3].astype(np.float32)
    return depth * up + np.float32(T_world_cam[2, 3])


def world_points(
    depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, vs: np.ndarray, us: np.ndarray
) -> np.ndarray:
    """World points (m) the pixels (``vs``, ``us``) see, [len(vs), 3]."""
    H, W = depth.shape
    cam = _pixel_rays(K, H, W)[vs, us] * depth[vs, us, None]
    return cam @ T_world_cam[:3, :3].T.astype(np.float32) + T_world_cam[:3, 3].astype(np.float32)


def geometric_segmentation(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    box_pos: np.ndarray,
    box_rot: np.ndarray,
    box_half: np.ndarray,
    table_z: float,
    tol: float = 0.002,
    lateral_tol: float = 0.0003,
    region: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """Instance segmentation from the depth image and the boxes' true poses (slot + 1, 0 = background).

    Each pixel is back-projected to the surface it sees; a point above the table belongs to the box whose
    volume contains it (tight sideways, so a table point beside a box is not the box; loose along the box's
    height for depth quantisation). All boxes are tested at once on the few pixels above the table, so this
    costs a fraction of a second render pass; it matches the rendered segmentation except on boundary pixels
    (mean IoU 0.99 per box on multi_drug and clutter). ``region`` (v0, v1, u0, u1): segment only those rows and
    columns (the rest stays 0), at a cost in proportion to its area.
    """
    H, W = depth.shape
    seg = np.zeros((H, W), dtype=np.int64)
    if len(box_pos) == 0:
        return seg
    rays = _pixel_rays(K, H, W).reshape(-1, 3)
    flat = depth.reshape(-1)
    floor = np.float32(table_z + 0.001 - T_world_cam[2, 3])
    # World height of the surface a pixel sees is depth * (world-z component of its ray) + camera height.
    if region is None:
        up = rays @ T_world_cam[2, :3].astype(np.float32)
        above = np.flatnonzero(flat * up > floor)
    else:
        v0, v1, u0, u1 = region
        pixels = (np.arange(v0, v1)[:, None] * W + np.arange(u0, u1)[None, :]).ravel()
        up = rays[pixels] @ T_world_cam[2, :3].astype(np.float32)
        above = pixels[flat[pixels] * up > floor]
    if above.size == 0:
        return seg
    pts = rays[above] * flat[above, None]  # camera frame, float32
    # Box frames straight from the camera frame: local_b = (p - c_b) @ R_b with c_b, R_b in camera coordinates.
    R_cw = T_world_cam[:3, :3].T
    c_cam = ((box_pos - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]).astype(np.float32)  # [B, 3]
    R_cam = np.einsum("ij,bjk->bik", R_cw, box_rot).astype(np.float32)  # [B, 3, 3]: box axes in camera frame
    B = len(box_pos)
    local = (pts @ R_cam.transpose(1, 0, 2).reshape(3, 3 * B)).reshape(-1, B, 3) - np.einsum(
        "bj,bjk->bk", c_cam, R_cam
    )  # [N, B, 3] in one matmul
    out = np.abs(local) - box_half.astype(np.float32)[None]
    ox, oy, oz = out[..., 0], out[..., 1], out[..., 2]
    inside = (ox <= lateral_tol) & (oy <= lateral_tol) & (oz <= tol)
    excess = np.where(inside, np.maximum(np.maximum(ox, oy), oz), np.inf)  # max over a size-3 axis is slow
    best = excess.argmin(axis=1)
    hit = np.isfinite(excess[np.arange(len(best)), best])
    seg.ravel()[above[hit]] = best[hit] + 1
    return seg
