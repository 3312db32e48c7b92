"""A learned drug detector: a small fully convolutional network, then vote clustering and one box per pack.

Why this design (measured on the 2-core CPU machine, one thread, see README "Learned detector"): torchvision's
smallest detectors take ~70-110 ms per image on 4 cores, far from 70 images/s on one; this network takes ~5 ms
for a 256x256 RGB-D frame, and the decoding below ~1-2 ms.

The network (:class:`DrugSegNet`, ~0.14 M parameters, a 3-level U-Net) sees the frame at half resolution
(128x128: RGB and height above the table) and predicts on a stride-4 grid (64x64 cells of 4x4 camera pixels):

* ``logits`` [1 + drugs]: background or the drug whose *visible top face* covers the cell (side faces and
  packs hidden under others are background);
* ``offset`` [2]: the vector from the cell to the centre of its pack's *whole* top face (also under occluders);
* ``log_size`` [2]: log of the whole top face's long and short side (pixels);
* ``angle`` [2]: cos 2 theta, sin 2 theta of the long side (the doubled angle has no pi ambiguity).

Decoding (:func:`decode`): per drug class, every cell votes for its pack's centre; peaks of the vote map are the
packs, each cell joins its nearest peak, and a pack's box is the mean of its cells' centre, size and angle
predictions. Two touching packs of the same drug are told apart by their centres, and a pack split in two by
one lying on it is one pack because both parts vote for the same centre. The cells that joined a pack are its
visible top face (:attr:`LearnedDetection.visible`).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import logging
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pharmapick.perception.depth import height_above_table
from pharmapick.perception.detectors import LEARNED_RUNTIMES, Detection, Frame, canonical_box

__all__ = [
    "DEFAULT_WEIGHTS",
    "DetectorNetConfig",
    "DrugSegNet",
    "LearnedDetection",
    "LearnedDetector",
    "decode",
    "load_detector_net",
    "net_input",
    "save_detector_net",
]

INPUT_DOWNSAMPLE = 2  # camera pixels per network input pixel side (the default; DetectorNetConfig.input_downsample)
STRIDE = 2 * INPUT_DOWNSAMPLE  # camera pixels per output cell side at the default input
HEIGHT_SCALE_MM = 50.0  # input height channel: millimetres above the table / this
OFFSET_SCALE_PX = 32.0  # offsets are predicted in units of this many camera pixels
SIZE_SCALE_PX = 32.0  # log_size is log(side / this)
_LOG = logging.getLogger("pharmapick.detector")
DEFAULT_WEIGHTS = "learned_detector.pt"
AGNOSTIC_WEIGHTS = "learned_detector_agnostic.pt"
"""The class-agnostic weights (one class for every pack), the default where packs carry codes (catalogue=generated)."""
TOTE_WEIGHTS = "learned_detector_tote.pt"
"""The class-agnostic weights on the full 256 x 256 picture (``input_downsample=1``), the default in the tote (dense
packs seen from its higher camera: the smallest a few pixels wide) where packs carry codes."""
"""File name of the shipped weights in ``pharmapick/perception/detector/weights/`` (provenance: the .json beside it)."""


@dataclass
class DetectorNetConfig:
    """Shape of a :class:`DrugSegNet` (stored beside its weights)."""

    n_drugs: int = 10
    """Drug classes (the catalogue's size); class 0 of the logits is background."""
    widths: tuple[int, int, int] = (16, 32, 64)
    """Channels at strides 2, 4 and 8 of the network input."""
    input_downsample: int = INPUT_DOWNSAMPLE
    """Camera pixels per network input pixel side: 2 (the 256 x 256 picture seen at 128 x 128) or 1 (the full
    picture, for dense totes whose smallest packs are a few pixels wide)."""

    @property
    def stride(self) -> int:
        """Camera pixels per output cell side (the network predicts at half its input's resolution)."""
        return 2 * int(self.input_downsample)


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class DrugSegNet(nn.Module):
    """U-Net-like FCN: [B, 4, 128, 128] uint8-scaled input -> [B, 1 + drugs + 6, 64, 64] per-cell predictions."""

    def __init__(self, cfg: DetectorNetConfig | None = None):
        super().__init__()
        self.cfg = cfg or DetectorNetConfig()
        c1, c2, c3 = self.cfg.widths
        self.enc1 = nn.Sequential(_conv(4, c1, 2), _conv(c1, c1))  # 64x64
        self.enc2 = nn.Sequential(_conv(c1, c2, 2), _conv(c2, c2))  # 32x32
        # Dilated convolutions at 16x16 give a ~100-camera-pixel receptive field: a large pack's far centre.
        self.enc3 = nn.Sequential(_conv(c2, c3, 2), _conv(c3, c3, dilation=2), _conv(c3, c3, dilation=4))
        self.dec2 = _conv(c3 + c2, c2)
        self.dec1 = _conv(c2 + c1, c1)
        self.head = nn.Conv2d(c1, 1 + self.cfg.n_drugs + 6, 1)
        scale = torch.tensor([1 / 255.0] * 3 + [1 / HEIGHT_SCALE_MM]).view(1, 4, 1, 1)
        self.register_buffer("input_scale", scale, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x``: uint8 or float [B, 4, H, W] as :func:`net_input` makes it (RGB 0-255, height in mm)."""
        x = x.float() * self.input_scale
        a = self.enc1(x)
        b = self.enc2(a)
        c = self.enc3(b)
        b = self.dec2(torch.cat([F.interpolate(c, scale_factor=2.0), b], 1))
        a = self.dec1(torch.cat([F.interpolate(b, scale_factor=2.0), a], 1))
        return self.head(a)

    def split(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(logits, offset, log_size, angle) of a forward output."""
        n = 1 + self.cfg.n_drugs
        return out[:, :n], out[:, n : n + 2], out[:, n + 2 : n + 4], out[:, n + 4 : n + 6]


def fused_for_inference(net: DrugSegNet) -> DrugSegNet:
    """An eval-mode copy of ``net`` with each batch norm folded into its convolution, in channels-last layout:
    ~1.7x faster on one CPU thread (MKL-DNN's preferred layout), equal to ~1e-5 (tested)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    fast = copy.deepcopy(net).eval()
    for module in fast.modules():
        if isinstance(module, nn.Sequential) and len(module) == 3 and isinstance(module[1], nn.BatchNorm2d):
            module[0] = fuse_conv_bn_eval(module[0], module[1])
            module[1] = nn.Identity()
    return fast.to(memory_format=torch.channels_last)


def net_input(
    rgb: np.ndarray, depth: np.ndarray, table_depth: np.ndarray, downsample: int = INPUT_DOWNSAMPLE
) -> np.ndarray:
    """The network's input [4, H/d, W/d] uint8 (``d`` = ``downsample``): RGB and height above the table in mm
    (clipped to 0-255)."""
    h_mm = np.clip(height_above_table(depth, table_depth) * 1000.0, 0.0, 255.0)
    size = (rgb.shape[1] // downsample, rgb.shape[0] // downsample)
    if downsample == 1:
        small_rgb, small_h = rgb, h_mm.astype(np.float32)
    else:
        small_rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        small_h = cv2.resize(h_mm.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    out = np.empty((4, size[1], size[0]), np.uint8)
    out[:3] = np.moveaxis(small_rgb, -1, 0)
    out[3] = np.rint(small_h).astype(np.uint8)
    return out


@functools.lru_cache(maxsize=8)
def cell_centres(rows: int, cols: int, stride: int = STRIDE) -> np.ndarray:
    """Camera-pixel (u, v) of every output cell's centre (cells of ``stride`` camera pixels), [rows, cols, 2]
    float32 (cached: read-only)."""
    half = (stride - 1) / 2.0
    v, u = np.mgrid[0:rows, 0:cols].astype(np.float32) * stride + half
    out = np.stack([u, v], axis=-1)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class LearnedDetection(Detection):
    """A :class:`Detection` with the pack's visible (unoccluded) top face, as the learned detector saw it.

    ``cells`` [n, 2] int (row, col) are the output cells (``stride`` camera pixels a side) the network saw as this
    pack's top face: the visible part (several pieces when another pack lies across this one). :meth:`visible_mask`
    gives it in camera pixels, :meth:`visible_polygons` as outlines; ``visible_px`` is its area in camera pixels.
    """

    cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int16), compare=False, repr=False)
    visible_px: int = 0
    stride: int = field(default=STRIDE, compare=False, repr=False)

    def visible_mask(self, height: int, width: int) -> np.ndarray:
        """The visible top face as a bool mask [height, width] (camera pixels)."""
        s = self.stride
        rows, cols = -(-height // s), -(-width // s)
        small = np.zeros((rows, cols), bool)
        small[self.cells[:, 0], self.cells[:, 1]] = True
        return np.repeat(np.repeat(small, s, 0), s, 1)[:height, :width]

    def visible_polygons(self, height: int, width: int) -> list[np.ndarray]:
        """Outlines of the visible top face (``cv2.findContours``, camera pixels, int32 [P, 2] each)."""
        mask = self.visible_mask(height, width).astype(np.uint8)
        polys, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        return [p.reshape(-1, 2) for p in polys]


def decode(
    logits: np.ndarray,
    offset: np.ndarray,
    log_size: np.ndarray,
    angle: np.ndarray,
    *,
    min_cells: int = 2,
    peak_radius: int = 2,
    join_radius_px: float = 14.0,
    stride: int = STRIDE,
) -> list[LearnedDetection]:
    """Packs from one frame's network output ([C, h, w] arrays, cells of ``stride`` camera pixels): vote clustering
    per drug class (module doc).

    ``min_cells``: fewest cells a pack needs (at stride 4; scaled to the same area at another stride);
    ``peak_radius``: vote peaks closer than this many cells (at stride 4: the same camera distance at another)
    are one; ``join_radius_px``: a cell whose vote lands farther than this from every peak of its class is dropped.
    """
    area = (STRIDE / stride) ** 2  # cells per stride-4 cell
    min_cells = max(1, int(round(min_cells * area)))
    peak_radius = max(1, int(round(peak_radius * STRIDE / stride)))
    C, rows, cols = logits.shape
    cls = logits.argmax(0)
    ii, jj = np.nonzero(cls)
    if ii.size == 0:
        return []
    c = cls[ii, jj]  # class per foreground cell
    v = (
        cell_centres(rows, cols, stride)[ii, jj] + offset[:, ii, jj].T * OFFSET_SCALE_PX
    )  # its pack-centre vote, camera px
    # Vote maps of all classes at once: [rows, cols, C] (OpenCV filters channels independently).
    vr = np.clip((v[:, 1] // stride).astype(np.int64), 0, rows - 1)
    vc = np.clip((v[:, 0] // stride).astype(np.int64), 0, cols - 1)
    acc = np.bincount((vr * cols + vc) * C + c, minlength=rows * cols * C).astype(np.float32).reshape(rows, cols, C)
    acc = cv2.GaussianBlur(acc, (5, 5), 1.0)
    kernel = np.ones((2 * peak_radius + 1, 2 * peak_radius + 1), np.uint8)
    peak = (acc >= cv2.dilate(acc, kernel)) & (acc >= 0.5)
    peak[..., 0] = False
    pr, pc, pk = np.nonzero(peak)
    if pr.size == 0:
        return []
    peaks = cell_centres(rows, cols, stride)[pr, pc]
    # Each cell joins the nearest peak of its own class within join_radius_px.
    d = np.linalg.norm(v[:, None, :] - peaks[None], axis=-1)
    d[c[:, None] != pk[None, :]] = np.inf
    owner = d.argmin(1)
    owner[d[np.arange(len(v)), owner] > join_radius_px] = -1
    keep = owner >= 0
    owner, v, ii, jj = owner[keep], v[keep], ii[keep], jj[keep]
    K = len(peaks)
    n = np.bincount(owner, minlength=K)
    good = np.flatnonzero(n >= min_cells)
    if good.size == 0:
        return []

    def mean(values: np.ndarray) -> np.ndarray:
        return np.bincount(owner, values, minlength=K)[good] / n[good]

    cx, cy = mean(v[:, 0]), mean(v[:, 1])
    w, h = np.exp(mean(log_size[0, ii, jj])) * SIZE_SCALE_PX, np.exp(mean(log_size[1, ii, jj])) * SIZE_SCALE_PX
    theta = 0.5 * np.arctan2(mean(angle[1, ii, jj]), mean(angle[0, ii, jj]))
    z = logits[:, ii, jj]
    prob = np.exp(z - z.max(0, keepdims=True))
    prob /= prob.sum(0, keepdims=True)
    member = np.zeros((K, len(owner)), np.float32)
    member[owner, np.arange(len(owner))] = 1.0
    p_drug = (member[good] @ prob[1:].T) / n[good, None]  # [packs, drugs] mean probabilities
    order = np.argsort(owner, kind="stable")
    groups = np.split(np.stack([ii, jj], 1)[order].astype(np.int16), np.cumsum(n)[:-1])
    out = []
    for t, k in enumerate(good):
        drug = int(p_drug[t].argmax())
        out.append(
            LearnedDetection(
                *canonical_box(cx[t], cy[t], w[t], h[t], theta[t]),
                drug=drug,
                confidence=float(p_drug[t, drug]),
                cells=groups[k],
                visible_px=int(n[k]) * stride * stride,
                stride=stride,
            )
        )
    out.sort(key=lambda det: -det.visible_px)
    return out


def _weights_dir():
    return resources.files("pharmapick.perception.detector") / "weights"


ONNX_SOURCE_KEY = "pharmapick.source_sha256"
"""ONNX metadata key: the sha256 of the weights file the network was exported from."""


def sha256_of(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def onnx_beside(weights: str | Path) -> Path:
    """Where the ONNX export of ``weights`` lives: the same name with ``.onnx``."""
    return Path(weights).with_suffix(".onnx")


def default_weights_path() -> Path:
    """The shipped default weights as a file path (the package's data directory)."""
    return Path(str(_weights_dir() / DEFAULT_WEIGHTS))


def agnostic_weights_path() -> Path:
    """The shipped class-agnostic weights as a file path."""
    return Path(str(_weights_dir() / AGNOSTIC_WEIGHTS))


def tote_weights_path() -> Path:
    """The shipped class-agnostic full-resolution weights for the tote as a file path."""
    return Path(str(_weights_dir() / TOTE_WEIGHTS))


def default_weights_for(coded: bool, layout: str | None = None) -> Path:
    """The shipped weights ``detector=learned`` uses without ``weights=``: per drug on the paper's catalogue; where
    packs carry codes, class-agnostic (identity from the code), on the full picture in the tote."""
    if not coded:
        return default_weights_path()
    return tote_weights_path() if layout == "tote" else agnostic_weights_path()


def ort_session(path: str | Path, threads: int = 1):
    """An onnxruntime CPU session of the graph at ``path`` on ``threads`` threads (the detector's and the exported
    policy's)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = max(1, int(threads))
    options.log_severity_level = 3
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def onnx_session(weights: str | Path, threads: int = 1):
    """An onnxruntime session of the export beside ``weights`` (same name, ``.onnx``) when it was exported from
    exactly these weights (its recorded sha256), else None (also for an export onnxruntime cannot read: logged)."""
    path = onnx_beside(weights)
    if not path.is_file():
        return None
    try:
        session = ort_session(path, threads)
    except Exception as err:  # noqa: BLE001 - onnxruntime raises its own classes: an unreadable export is not used
        _LOG.warning("ignoring the ONNX export %s: %s", path, " ".join(str(err).split())[:200])
        return None
    source = session.get_modelmeta().custom_metadata_map.get(ONNX_SOURCE_KEY)
    return session if source == sha256_of(weights) else None


def save_detector_net(net: DrugSegNet, path: str | Path, provenance: dict | None = None) -> None:
    """Write the weights (a plain tensor state dict) and a JSON beside them: the net's shape and provenance."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v.detach().cpu() for k, v in net.state_dict().items()}, path)
    shape = {"n_drugs": net.cfg.n_drugs, "widths": list(net.cfg.widths), "input_downsample": net.cfg.input_downsample}
    meta = {"net": shape, **(provenance or {})}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")


def load_detector_net(path: str | Path | None = None) -> DrugSegNet:
    """Load a network written by :func:`save_detector_net` (None: the shipped default weights), in eval mode."""
    if path is None:
        ref = _weights_dir() / DEFAULT_WEIGHTS
        with resources.as_file(ref) as p:
            return load_detector_net(p)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"detector weights {str(path)!r} not found; train them with python -m pharmapick.perception.detector.train"
        )
    meta_path = path.with_suffix(".json")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{str(meta_path)!r} (the network's shape, written beside the weights) not found")
    meta = json.loads(meta_path.read_text())["net"]
    shape = DetectorNetConfig(
        n_drugs=int(meta["n_drugs"]),
        widths=tuple(meta["widths"]),
        input_downsample=int(meta.get("input_downsample", INPUT_DOWNSAMPLE)),  # weights before it: 2
    )
    net = DrugSegNet(shape)
    net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return net.eval()


class LearnedDetector:
    """The detector train.py uses with ``detector=learned``: ``detector(frame) -> list[LearnedDetection]``.

    Needs the frame's RGB, depth and the table (K, extrinsics and table height, or a plane fitted to the depth).
    """

    def __init__(
        self,
        net: DrugSegNet | None = None,
        n_drugs: int | None = None,
        fast: bool = True,
        session=None,
        **decode_kwargs,
    ):
        self.net = (net if net is not None else load_detector_net()).eval()
        self.fast = fast
        self.session = session  # an onnxruntime session of the same network (:func:`onnx_session`), or None
        self._fast_net = fused_for_inference(self.net) if fast and session is None else None
        self.agnostic = self.net.cfg.n_drugs == 1
        """One class for every pack (identity from the pack's code): any catalogue's packs, detections of drug 0."""
        if n_drugs is not None and n_drugs != self.net.cfg.n_drugs and not self.agnostic:
            raise ValueError(
                f"the detector's weights know {self.net.cfg.n_drugs} drugs but the catalogue has {n_drugs}; "
                "use detector=oracle or detector=depth, or train weights for this catalogue "
                "(python -m pharmapick.perception.detector.train)"
            )
        self.decode_kwargs = decode_kwargs
        self._table_key: bytes | None = None
        self._table: np.ndarray | None = None

    def _table_depth(self, frame: Frame) -> np.ndarray | None:
        if frame.K is None or frame.T_world_cam is None or frame.table_height is None:
            return frame.table_depth()
        key = np.asarray(frame.K).tobytes() + np.asarray(frame.T_world_cam).tobytes() + str(frame.depth.shape).encode()
        if key != self._table_key:  # the camera is fixed: the table's depth map is computed once
            self._table_key, self._table = key, frame.table_depth()
        return self._table

    @classmethod
    def from_weights(
        cls, weights: str | Path | None = None, n_drugs: int | None = None, runtime: str = "auto"
    ) -> LearnedDetector:
        """The detector of ``weights`` (None: the shipped ones) on ``runtime`` (one of
        :data:`~pharmapick.perception.detectors.LEARNED_RUNTIMES`)."""
        if runtime not in LEARNED_RUNTIMES:
            raise ValueError(f"runtime={runtime!r}: must be one of {', '.join(LEARNED_RUNTIMES)}")
        path = Path(weights) if weights is not None else default_weights_path()
        net = load_detector_net(path)
        session = onnx_session(path, torch.get_num_threads()) if runtime != "torch" else None
        if session is None and runtime == "onnxruntime":
            raise FileNotFoundError(
                f"no ONNX export of {str(path)!r} beside it; python -m pharmapick.perception.detector.export {path}"
            )
        if session is None and runtime == "auto":
            _LOG.info("learned detector on torch: no ONNX export of %s beside it", path)
        return cls(net, n_drugs=n_drugs, session=session)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        """The network's output (``fast``: :func:`fused_for_inference`'s copy, channels-last input)."""
        if self._fast_net is None:
            return self.net(x)
        return self._fast_net(x.contiguous(memory_format=torch.channels_last))

    def detect_input(self, x: np.ndarray) -> list[LearnedDetection]:
        """Detect from a :func:`net_input` array [4, h, w]."""
        if self.session is not None:
            out = torch.from_numpy(self.session.run(None, {"x": np.ascontiguousarray(x)[None]})[0])
        else:
            with torch.inference_mode():
                out = self._forward(torch.from_numpy(x)[None])
        parts = [p[0].numpy() for p in self.net.split(out)]
        return decode(*parts, stride=self.net.cfg.stride, **self.decode_kwargs)

    def __call__(self, frame: Frame) -> list[LearnedDetection]:
        """Detect every visible pack of a frame."""
        table = self._table_depth(frame)
        if table is None:
            return []
        return self.detect_input(net_input(frame.rgb, frame.depth, table, self.net.cfg.input_downsample))
