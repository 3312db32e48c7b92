"""Identity from the pack's own code: read each detected pack's GS1 DataMatrix and choose the requested pack by FEFO.

The detector says where packs are; what they are comes from their printed code, read from a window of the overhead
camera's full-resolution sensor around each detection (the camera hands out windows, as industrial cameras read out
a region of interest: :meth:`pharmapick.sim.cell.stock.Stock.code_view`). So a SKU the detector never saw is found
like any other, and the detector's class, where it has one, is not used.

:class:`CodeIdentifier` is what :class:`~pharmapick.perception.transforms.CandidateRegions` calls to choose the target
detection: among the packs whose code reads as the requested GTIN, the one of the earliest expiry that is not expired
on ``today`` (first expiry, first out); the status says why none was chosen (no code read as the requested drug, or
only expired packs of it). A code that does not decode identifies nothing: it is never guessed from the picture.
Packs whose measured footprint is far larger or smaller than the requested SKU's (master data, as pharmacies measure
packs at intake; smaller allows for a partly covered face) are not read, which saves windows in dense scenes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.gs1 import PackCode, read_codes_at
from pharmapick.perception.detectors import Detection, Frame
from pharmapick.perception.transforms import PerceptionStatus, visible_face
from pharmapick.sim.catalogue import Catalogue

__all__ = ["CodeIdentifier", "CodeRead"]

View = Callable[[int, int, int, int, int], np.ndarray]
"""``view(u0, v0, width, height, binning) -> uint8 RGB``: a window of the full sensor read at 1/binning of its
resolution (top-left pixel and size in binned pixels)."""


@dataclass(frozen=True)
class CodeRead:
    """One detection's read: its index in the detections and the code (None: nothing decoded)."""

    index: int
    code: PackCode | None


class CodeIdentifier:
    """Choose the requested pack among detections by reading their codes (see the module docstring)."""

    def __init__(
        self,
        view: View,
        scale: int,
        catalogue: Catalogue,
        today: str,
        margin_px: float = 2.0,
        size_slack: float = 0.3,
        max_reads: int = 24,
        code_side_m: float = 0.016,
    ):
        self.view, self.scale, self.catalogue, self.today = view, int(scale), catalogue, str(today)
        self.margin_px, self.size_slack, self.max_reads = float(margin_px), float(size_slack), int(max_reads)
        self.locate_factor = 3
        """The locating pass reads the window at 1/this of the full resolution."""
        self.code_side_m = float(code_side_m)
        """The largest printed code expected (m, quiet zone included: GS1 modules of at most ~0.55 mm)."""
        self.code_px = 64
        """A code's side on the full sensor (pixels; set per frame from its depth): the locating pass's square."""
        self.spots = 2
        """Located spots tried per pack, best first."""
        self.last_reads: list[CodeRead] = []

    @staticmethod
    def _corners(det: Detection) -> np.ndarray:
        """The detection's rotated box as its 4 corners, float32 [4, 2] (picture pixels)."""
        return cv2.boxPoints(((det.cx, det.cy), (det.w, det.h), float(np.degrees(det.theta)))).astype(np.float32)

    def window(self, det: Detection, shape: tuple[int, int]) -> tuple[int, int, int, int]:
        """(u0, v0, width, height) on the full sensor of the detection's box, ``margin_px`` picture pixels wider."""
        corners = self._corners(det)
        lo = np.clip(corners.min(0) - self.margin_px, 0, [shape[1], shape[0]])
        hi = np.clip(corners.max(0) + self.margin_px, 0, [shape[1], shape[0]])
        s = self.scale
        u0, v0 = int(np.floor((lo[0] + 0.5) * s)), int(np.floor((lo[1] + 0.5) * s))
        u1, v1 = int(np.ceil((hi[0] + 0.5) * s)), int(np.ceil((hi[1] + 0.5) * s))
        return u0, v0, max(1, u1 - u0), max(1, v1 - v0)

    def read(self, det: Detection, shape: tuple[int, int], face: np.ndarray | None = None) -> PackCode | None:
        """The code printed on the detected pack (the first valid GS1 pack code whose centre lies on the pack's
        visible face ``face`` [H, W] bool, or inside the detection's box without one: a neighbour's code in the same
        window is not this pack's), or None.

        Two passes, as code readers locate before they decode: the window at 1/:attr:`locate_factor` of the full
        resolution shows where code-like texture is (dense edges in both directions over a code-sized square); each
        of the best :attr:`spots` spots is then read from a small full-resolution window around it. When none
        decodes, the whole window is read at full resolution."""
        u0, v0, w, h = self.window(det, shape)
        f = self.locate_factor
        box = self._corners(det)
        coarse = self.view(u0 // f, v0 // f, max(1, -(-w // f)), max(1, -(-h // f)), f)
        for cu, cv in self._code_spots(cv2.cvtColor(coarse, cv2.COLOR_RGB2GRAY)):
            side = int(round(1.8 * self.code_px))
            fu, fv = u0 - u0 % f + cu * f - side // 2, v0 - v0 % f + cv * f - side // 2
            code = self._own(self.view(fu, fv, side, side, 1), fu, fv, box, face)
            if code is not None:
                return code
        # Nothing located decoded: read the whole window at full resolution once (slower, rarely needed).
        return self._own(self.view(u0, v0, w, h, 1), u0, v0, box, face)

    def _own(self, rgb: np.ndarray, u0: int, v0: int, box: np.ndarray, face: np.ndarray | None) -> PackCode | None:
        """The first code decoded in a full-resolution window (top-left (u0, v0) on the sensor) whose centre lies on
        ``face`` (or inside ``box`` without one; picture pixels), or None."""
        for code, (x, y) in read_codes_at(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)):
            u, v = (u0 + x + 0.5) / self.scale - 0.5, (v0 + y + 0.5) / self.scale - 0.5  # sensor -> picture pixels
            if face is not None:
                H, W = face.shape
                iu, iv = int(round(u)), int(round(v))
                if 0 <= iv < H and 0 <= iu < W and face[max(0, iv - 1) : iv + 2, max(0, iu - 1) : iu + 2].any():
                    return code
            elif cv2.pointPolygonTest(box, (float(u), float(v)), False) >= 0:
                return code
        return None

    def _code_spots(self, gray: np.ndarray) -> list[tuple[int, int]]:
        """Up to :attr:`spots` centres (coarse pixels) of code-sized squares of dense edges, best first."""
        g = gray.astype(np.float32)
        gx, gy = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)), np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1))
        k = max(3, int(self.code_px // self.locate_factor))
        # both directions: a straight label edge is strong in one only
        energy = cv2.boxFilter(np.minimum(gx, gy), -1, (k, k), normalize=True)
        spots = []
        for _ in range(self.spots):
            v, u = np.unravel_index(int(np.argmax(energy)), energy.shape)
            if energy[v, u] <= 1.0:
                break
            spots.append((int(u), int(v)))
            energy[max(0, v - k) : v + k + 1, max(0, u - k) : u + k + 1] = 0.0
        return spots

    def _plausible(self, det: Detection, frame: Frame, drug: int) -> bool:
        """The detection's footprint (at the depth under its centre) is neither far bigger nor far smaller than the
        requested SKU's (smaller within twice the slack: a partly covered face shows less)."""
        if frame.K is None:
            return True
        H, W = frame.depth.shape[:2]
        u, v = int(np.clip(round(det.cx), 0, W - 1)), int(np.clip(round(det.cy), 0, H - 1))
        z = float(frame.depth[v, u])
        if not np.isfinite(z) or z <= 0:
            return True
        f = float(frame.K[0, 0])
        long_m, short_m = max(det.w, det.h) * z / f, min(det.w, det.h) * z / f
        length, width = self.catalogue[drug].size_m[:2]
        big, small = 1.0 + self.size_slack, 1.0 - 2 * self.size_slack  # a face shows partly: allow much smaller
        too_big = long_m > length * big + 0.01 or short_m > width * big + 0.01
        too_small = long_m < length * small - 0.01 or short_m < width * small - 0.01
        return not (too_big or too_small)

    def __call__(self, frame: Frame, dets: list[Detection], drug: int) -> tuple[Detection | None, int]:
        """(the detection to pick, status): FEFO among the packs whose code reads as ``drug``'s GTIN."""
        gtin = self.catalogue[drug].gtin.zfill(14)
        shape = frame.depth.shape[:2]
        if frame.K is not None:  # the code's size on the full sensor, at the scene's median depth
            z = frame.depth[np.isfinite(frame.depth) & (frame.depth > 0)]
            if z.size:
                self.code_px = int(np.ceil(self.code_side_m * float(frame.K[0, 0]) * self.scale / float(np.median(z))))
        order = sorted(
            (i for i, d in enumerate(dets) if self._plausible(d, frame, drug)), key=lambda i: -dets[i].w * dets[i].h
        )
        reads = [CodeRead(i, self.read(dets[i], shape, visible_face(frame, dets[i]))) for i in order[: self.max_reads]]
        self.last_reads = reads
        mine = [r for r in reads if r.code is not None and r.code.gtin == gtin]
        fresh = [r for r in mine if not r.code.expired(self.today)]
        if fresh:
            best = min(fresh, key=lambda r: (r.code.expiry, r.index))
            return dets[best.index], PerceptionStatus.OK
        if mine:
            return None, PerceptionStatus.EXPIRED_ONLY
        return None, PerceptionStatus.CODE_UNREAD
