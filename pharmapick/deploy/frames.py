"""Camera frames from files, in one documented format (what ``python -m pharmapick.deploy plan`` and the server read).

A frame is three files:

* ``rgb``: a PNG or JPEG (8-bit colour), or a ``.npy`` uint8 [H, W, 3] array (RGB order);
* ``depth``: a 16-bit single-channel PNG of z-depth in units of ``depth_scale`` metres (a RealSense-style depth
  PNG: millimetres by default; 0 = no reading), or a ``.npy`` float32 [H, W] array in metres (0 or NaN = no reading);
* ``camera``: a JSON object with ``K`` (3x3 intrinsics, pixels; or ``fx``, ``fy``, ``cx``, ``cy``),
  ``T_world_cam`` (4x4 world-from-camera, OpenCV camera axes: x right, y down, z forward), optionally
  ``depth_scale`` (metres per depth PNG unit, default 0.001) and ``table_height`` (the table plane's world z in
  metres; without it a plane is fitted to the depth), and with a ``hires`` image its ``hires_scale``.

Coded stock (a policy trained on ``catalogue=generated``, :mod:`pharmapick.deploy.coded`) adds two files:

* ``hires``: the overhead camera's full-resolution sensor, a PNG (or ``.npy`` uint8 [s*H, s*W, 3]) of
  ``hires_scale`` = s times the picture's pixels per side (3328 x 3328 for the simulated tote's 256 x 256 picture,
  ~15 MB as PNG), from which the packs' codes are read;
* ``manifest``: a JSON object ``{"today": "YYYY-MM-DD", "skus": [{"name", "gtin", "size_mm"}, ...]}``, the SKUs the
  tote holds and the dispensing date.

:func:`save_frame` writes the format (``python -m pharmapick.deploy frames`` renders sample frames from the
simulated cell with it), :func:`load_frame` reads it, :func:`resize_frame` rescales a frame and its K.
:func:`image_info` reads an image's size from its PNG, JPEG or ``.npy`` header without decoding it, so
:func:`decode_rgb` and :func:`decode_depth` refuse an image over ``max_pixels`` before they spend its memory.
"""

from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

__all__ = [
    "CameraFrame",
    "decode_depth",
    "ImageInfo",
    "ImageTooLarge",
    "decode_rgb",
    "image_info",
    "image_size",
    "load_frame",
    "parse_camera",
    "render_frames",
    "resize_frame",
    "save_frame",
    "tile_sensor",
]

DEFAULT_DEPTH_SCALE = 0.001
"""Metres per unit of a 16-bit depth PNG (millimetres, as RealSense and most RGB-D SDKs write them)."""


@dataclass
class CameraFrame:
    """A frame as :meth:`~pharmapick.deploy.GraspPlanner.plan` takes it."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    table_height: float | None = None
    hires: np.ndarray | None = None
    """Coded stock: the full-resolution sensor, uint8 [scale*H, scale*W, 3] RGB."""
    scale: int | None = None
    """Coded stock: the sensor's pixels per picture pixel (per side)."""
    manifest: dict | None = None
    """Coded stock: the tote's manifest, ``{"today": ..., "skus": [...]}``."""

    def coded(self) -> dict:
        """The keyword arguments of :meth:`~pharmapick.deploy.GraspPlanner.plan` for coded stock (none without)."""
        if self.hires is None and self.manifest is None:
            return {}
        return {"hires": self.hires, "scale": self.scale, "manifest": self.manifest}

    @classmethod
    def from_observation(cls, obs) -> tuple[CameraFrame, int]:
        """(the frame, the requested drug's index) of a simulated cell's observation (a tensordict of the env's
        keys): what ``frames``, ``bench deploy`` and the tests hand the planner."""
        o = {k: np.asarray(obs.get(k)) for k in ("rgb", "depth", "intrinsics", "extrinsics", "table_height")}
        frame = cls(o["rgb"], o["depth"][..., 0], o["intrinsics"], o["extrinsics"], float(o["table_height"].ravel()[0]))
        return frame, int(np.asarray(obs.get("target_drug")).ravel()[0])


def render_frames(
    config: dict, count: int, seed: int, overrides: list[str] | tuple[str, ...] = ()
) -> list[tuple[CameraFrame, str]]:
    """``count`` frames of a policy's own simulated cell (its training config with train.py ``overrides``), on the
    evaluation seeds ``seed, seed + 1, ...``, each with the requested drug's name. A cell of coded stock
    (``catalogue=generated``) also gives each frame its full-resolution sensor and the tote's manifest. Needs the
    simulator (imported here only)."""
    from pharmapick.analysis.evaluate import build_config
    from pharmapick.training.factories import make_pick_env

    env = make_pick_env(build_config({"config": config}, list(overrides)), seed=seed, evaluation=True)
    try:
        names = env.base_env.catalogue.names
        frames = []
        for i in range(count):
            env.set_seed(seed + i)
            frame, drug = CameraFrame.from_observation(env.reset())
            if env.base_env.task.codes:
                coded_frame(frame, env.base_env)
            frames.append((frame, names[drug]))
        return frames
    finally:
        env.close()


def coded_frame(frame: CameraFrame, base_env) -> CameraFrame:
    """Attach the simulated cell's full sensor (its code camera's windows, tiled) and the tote's manifest (the
    distinct SKUs of its packs, the cell's today) to ``frame`` (a frame of ``base_env`` as it is now)."""
    task = base_env.task
    stock, pick, catalogue = task.stock, task.pick, base_env.catalogue
    H, W = frame.rgb.shape[:2]
    frame.scale = int(stock.code_scale)
    frame.hires = tile_sensor(stock.code_view, H * frame.scale, W * frame.scale)
    skus = sorted({int(k) for k in pick.slot_drugs})
    frame.manifest = {
        "today": str(pick.today),
        "skus": [
            {"name": catalogue[k].name, "gtin": catalogue[k].gtin, "size_mm": list(catalogue[k].size_mm)} for k in skus
        ],
    }
    return frame


def tile_sensor(view, height: int, width: int, tile: int = 1024) -> np.ndarray:
    """The whole ``height`` x ``width`` sensor of a window callback (``view(u0, v0, w, h, 1)``), read in windows of
    at most ``tile`` pixels per side."""
    out = np.zeros((height, width, 3), np.uint8)
    for v in range(0, height, tile):
        for u in range(0, width, tile):
            w, h = min(tile, width - u), min(tile, height - v)
            out[v : v + h, u : u + w] = view(u, v, w, h, 1)
    return out


class ImageInfo(NamedTuple):
    """What an image's header says: ``kind`` (png, jpeg or npy), its size, bits per sample and channels."""

    kind: str
    width: int
    height: int
    bits: int
    channels: int

    @property
    def pixels(self) -> int:
        return self.width * self.height


_PNG = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels (a palette decodes to RGB)
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # TEM, RSTn: no length


def image_info(data: bytes) -> ImageInfo:
    """The header of PNG (IHDR), JPEG (its first SOFn segment) or ``.npy`` bytes, read without decoding the
    pixels; anything else, or a header that does not parse: a one-line ValueError (without the part's name)."""
    if data[:8] == _PNG:
        if len(data) < 33 or data[12:16] != b"IHDR":
            raise ValueError("a PNG without its IHDR header")
        width, height, bits, colour = struct.unpack(">IIBB", data[16:26])
        if not (0 < width < 2**31 and 0 < height < 2**31) or colour not in _PNG_CHANNELS:
            raise ValueError(f"a PNG with a malformed IHDR ({width} x {height}, colour type {colour})")
        return ImageInfo("png", width, height, bits, _PNG_CHANNELS[colour])
    if data[:2] == b"\xff\xd8":
        return _jpeg_info(data)
    if data[:6] == b"\x93NUMPY":
        return _npy_info(data)
    raise ValueError("no PNG, JPEG or .npy signature")


def image_size(data: bytes) -> tuple[int, int]:
    """(width, height) of PNG, JPEG or ``.npy`` bytes from the header alone (:func:`image_info`)."""
    info = image_info(data)
    return info.width, info.height


def _jpeg_info(data: bytes) -> ImageInfo:
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ValueError(f"a JPEG with a malformed segment at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _JPEG_STANDALONE:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if length < 2:
            raise ValueError(f"a JPEG with a malformed segment at byte {i}")
        if marker in _JPEG_SOF:
            if length < 8 or i + 10 > len(data):
                raise ValueError("a JPEG with a truncated frame header")
            bits, height, width, channels = struct.unpack(">BHHB", data[i + 4 : i + 10])
            if width == 0 or height == 0:
                raise ValueError(f"a JPEG of {width} x {height} pixels")
            return ImageInfo("jpeg", width, height, bits, channels)
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no frame header before
            break
        i += 2 + length
    raise ValueError("a JPEG without a frame header (SOFn)")


def _npy_info(data: bytes) -> ImageInfo:
    f = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"format version {version[0]}.{version[1]} (1.0 and 2.0 are read)")
    except ValueError as err:
        raise ValueError(f"a .npy with an unreadable header ({' '.join(str(err).split())[:120]})") from None
    if dtype.hasobject:
        raise ValueError("a .npy of Python objects (not read)")
    if len(shape) < 2:
        raise ValueError(f"a .npy image must be [H, W] or [H, W, C], got shape {list(shape)}")
    size = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if size > len(data) - f.tell():
        raise ValueError(f"a .npy whose header says {size} bytes of data, {len(data) - f.tell()} follow")
    channels = int(shape[2]) if len(shape) > 2 else 1
    return ImageInfo("npy", int(shape[1]), int(shape[0]), 8 * dtype.itemsize, channels)


class ImageTooLarge(ValueError):
    """An image whose header says more pixels than allowed (the server answers 413)."""


def _checked(data: bytes, name: str, max_pixels: int | None, what: str) -> ImageInfo:
    """The image's header, refused (one-line ValueError) where it is empty, unreadable or over ``max_pixels``."""
    if not data:
        raise ValueError(f"{name} is empty")
    try:
        info = image_info(data)
    except ValueError as err:
        raise ValueError(f"{name}: {what} ({err})") from None
    if max_pixels is not None and info.pixels > max_pixels:
        raise ImageTooLarge(
            f"{name} is {info.width} x {info.height} = {info.pixels} pixels, over the limit of {max_pixels}"
        )
    return info


def decode_rgb(data: bytes, name: str = "rgb", max_pixels: int | None = None) -> np.ndarray:
    """RGB uint8 [H, W, 3] from PNG/JPEG bytes or ``.npy`` bytes; unreadable, or a header of more than
    ``max_pixels`` (width x height; :class:`ImageTooLarge`, before anything is decoded): a one-line ValueError."""
    info = _checked(data, name, max_pixels, "not a PNG/JPEG image nor a .npy array")
    if info.kind == "npy":
        arr = _npy(data, name)
        if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
            raise ValueError(f"{name}: a .npy rgb must be uint8 [H, W, 3], got {arr.dtype} {list(arr.shape)}")
        return arr
    if info.bits != 8:
        raise ValueError(f"{name}: a {info.bits}-bit {info.kind.upper()}; rgb must be 8-bit colour")
    bgr = _imdecode(data, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{name}: not a PNG/JPEG image nor a .npy array (its pixels do not decode)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def decode_depth(
    data: bytes, depth_scale: float = DEFAULT_DEPTH_SCALE, name: str = "depth", max_pixels: int | None = None
) -> np.ndarray:
    """Depth float32 [H, W] in metres (NaN where there is no reading) from a 16-bit PNG or ``.npy`` bytes; over
    ``max_pixels`` by its header: :class:`ImageTooLarge` before anything is decoded."""
    info = _checked(data, name, max_pixels, "not a PNG image nor a .npy array")
    if info.kind == "npy":
        arr = _npy(data, name)
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"{name}: a .npy depth must be float metres, got {arr.dtype}")
        return arr.astype(np.float32, copy=False)
    if info.kind != "png" or info.bits != 16 or info.channels != 1:
        raise ValueError(
            f"{name}: a depth PNG must be 16-bit single-channel, got a {info.bits}-bit {info.kind.upper()} of "
            f"{info.channels} channel(s)"
        )
    img = _imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise ValueError(f"{name}: not a PNG image nor a .npy array (its pixels do not decode)")
    depth = img.astype(np.float32) * np.float32(depth_scale)
    depth[img == 0] = np.nan
    return depth


def _imdecode(data: bytes, flags: int) -> np.ndarray | None:
    """``cv2.imdecode``, None for bytes it cannot read (it raises cv2.error for some instead of returning None)."""
    try:
        return cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error:
        return None


def _npy(data: bytes, name: str) -> np.ndarray:
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as err:
        raise ValueError(f"{name}: unreadable .npy ({' '.join(str(err).split())[:120]})") from None


def parse_camera(obj: dict) -> tuple[np.ndarray, np.ndarray, float, float | None]:
    """(K, T_world_cam, depth_scale, table_height) of a camera JSON object; a missing or malformed key: one line."""
    if not isinstance(obj, dict):
        raise ValueError("camera must be a JSON object with K (or fx, fy, cx, cy) and T_world_cam")
    try:
        if "K" in obj:
            K = np.asarray(obj["K"], dtype=np.float64)
        elif all(k in obj for k in ("fx", "fy", "cx", "cy")):
            K = np.array([[obj["fx"], 0, obj["cx"]], [0, obj["fy"], obj["cy"]], [0, 0, 1]], dtype=np.float64)
        else:
            raise ValueError("camera needs K (3x3) or fx, fy, cx, cy")
        if "T_world_cam" not in obj:
            raise ValueError("camera needs T_world_cam (4x4 world-from-camera)")
        T = np.asarray(obj["T_world_cam"], dtype=np.float64)
        scale = float(obj.get("depth_scale", DEFAULT_DEPTH_SCALE))
        table = obj.get("table_height")
        table = None if table is None else float(table)
    except (TypeError, ValueError, OverflowError) as err:
        raise ValueError(f"camera: {' '.join(str(err).split())[:160]}") from None
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise ValueError(f"camera: K must be 3x3 and T_world_cam 4x4, got {list(K.shape)} and {list(T.shape)}")
    if not 0 < scale < np.inf:
        raise ValueError(f"camera: depth_scale must be finite and > 0 metres per unit, got {scale}")
    if table is not None and not np.isfinite(table):
        raise ValueError(f"camera: table_height must be finite metres, got {table}")
    return K, T, scale, table


def load_frame(
    rgb: str | Path,
    depth: str | Path,
    camera: str | Path,
    hires: str | Path | None = None,
    manifest: str | Path | None = None,
) -> CameraFrame:
    """Read a frame from its three files, and for coded stock its ``hires`` image and tote ``manifest`` (see the
    module docstring; the hires image's scale is the camera's ``hires_scale``, else its size's ratio to rgb's)."""
    for p in (rgb, depth, camera, hires, manifest):
        if p is not None and not Path(p).is_file():
            raise FileNotFoundError(f"{p} not found")
    cam = _json_file(camera)
    K, T, scale, table = parse_camera(cam)
    frame = CameraFrame(
        decode_rgb(Path(rgb).read_bytes(), str(rgb)),
        decode_depth(Path(depth).read_bytes(), scale, str(depth)),
        K,
        T,
        table,
    )
    if hires is not None:
        frame.hires = decode_rgb(Path(hires).read_bytes(), str(hires))
        frame.scale = cam.get("hires_scale")
    if manifest is not None:
        frame.manifest = _json_file(manifest)
    return frame


def _json_file(path: str | Path):
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON ({err.msg} at line {err.lineno})") from None


def encode_depth_png(depth: np.ndarray, depth_scale: float = DEFAULT_DEPTH_SCALE) -> bytes:
    """A 16-bit depth PNG of ``depth`` (metres; non-finite or <= 0 -> 0, no reading)."""
    d = np.asarray(depth, np.float64)
    units = np.where(np.isfinite(d) & (d > 0), np.rint(d / depth_scale), 0)
    if units.max(initial=0) > 65535:
        raise ValueError(
            f"depth up to {d[np.isfinite(d)].max():.2f} m overflows a 16-bit PNG at depth_scale={depth_scale}"
        )
    ok, buf = cv2.imencode(".png", units.astype(np.uint16))
    assert ok
    return buf.tobytes()


def save_frame(
    directory: str | Path,
    name: str,
    rgb: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    table_height: float | None = None,
    depth_scale: float = DEFAULT_DEPTH_SCALE,
    hires: np.ndarray | None = None,
    scale: int | None = None,
    manifest: dict | None = None,
) -> dict[str, Path]:
    """Write ``<name>_rgb.png``, ``<name>_depth.png`` (16-bit, ``depth_scale`` m per unit) and
    ``<name>_camera.json`` into ``directory``, and for coded stock ``<name>_hires.png`` (the camera JSON then
    holds its ``hires_scale``) and ``<name>_manifest.json``; returns the paths."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    files = [("rgb", "png"), ("depth", "png"), ("camera", "json")]
    files += [("hires", "png")] * (hires is not None) + [("manifest", "json")] * (manifest is not None)
    paths = {k: d / f"{name}_{k}.{ext}" for k, ext in files}
    paths["rgb"].write_bytes(_png(rgb))
    paths["depth"].write_bytes(encode_depth_png(depth, depth_scale))
    cam = {"K": np.asarray(K).tolist(), "T_world_cam": np.asarray(T_world_cam).tolist(), "depth_scale": depth_scale}
    if table_height is not None:
        cam["table_height"] = float(table_height)
    if hires is not None:
        paths["hires"].write_bytes(_png(hires))
        cam["hires_scale"] = int(scale) if scale is not None else int(np.asarray(hires).shape[0] // np.shape(rgb)[0])
    if manifest is not None:
        paths["manifest"].write_text(json.dumps(manifest, indent=1) + "\n")
    paths["camera"].write_text(json.dumps(cam, indent=1) + "\n")
    return paths


def _png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.asarray(rgb, np.uint8), cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def resize_frame(
    rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame rescaled to ``size`` = (height, width), with K scaled to match (rgb: area average; depth: nearest,
    so no reading is blended with its neighbours)."""
    h, w = int(size[0]), int(size[1])
    sy, sx = h / rgb.shape[0], w / rgb.shape[1]
    rgb2 = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
    depth2 = cv2.resize(np.asarray(depth, np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
    K2 = np.asarray(K, np.float64).copy()
    K2[0, 0] *= sx
    K2[0, 2] = (K2[0, 2] + 0.5) * sx - 0.5
    K2[1, 1] *= sy
    K2[1, 2] = (K2[1, 2] + 0.5) * sy - 0.5
    return rgb2, depth2, K2
