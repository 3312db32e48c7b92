"""Identity from the pack's own code: read the GS1 DataMatrix codes of a view and choose the requested pack by FEFO.

The detector says where packs are; what they are comes from their printed code, read from windows of the overhead
camera's full-resolution sensor (the camera hands out windows, as industrial cameras read out a region of interest:
:meth:`pharmapick.sim.cell.stock.Stock.code_view`). So a SKU the detector never saw is found like any other, and the
detector's class, where it has one, is not used.

One pass over the view (:meth:`CodeIdentifier.read_view`): the spots of code-like texture are located once, on the
picture itself (the sensor binned: :func:`code_texture`, nothing rendered), small full-resolution windows are decoded
at the spots on each detection's visible face, and every code decoded counts for the detection whose visible face
holds its centre. What a view decoded is kept (:class:`ViewReads`): a second request on the same picture reads
nothing, and a picture changed only in places (a pack picked from a tote that stays) is read again only there.

:class:`CodeIdentifier` is what :class:`~pharmapick.perception.transforms.CandidateRegions` calls to choose the target
detection: among the packs whose code reads as the requested GTIN, the one of the earliest expiry that is not expired
on ``today`` (first expiry, first out; :attr:`CodeIdentifier.graspable_first` chooses within that expiry by the
face, :mod:`~pharmapick.perception.graspability`); the status says why none was chosen (no code read as
the requested drug, or only expired packs of it). A code that does not decode identifies nothing: it is never
guessed from the picture.
Packs whose measured footprint is far larger or smaller than the requested SKU's (master data, as pharmacies measure
packs at intake; smaller allows for a partly covered face) are not read for the request, which saves windows in
dense scenes. :attr:`CodeIdentifier.last_reads` says what identity made of every detection of the last request
(:class:`CodeRead`: index, code, SKU, source), e.g. to label frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from pharmapick.gs1 import PackCode, read_codes_at
from pharmapick.perception.depth import height_above_table
from pharmapick.perception.detectors import Detection, Frame
from pharmapick.perception.graspability import FaceGrade, grade_face
from pharmapick.perception.stacking import lying_on
from pharmapick.perception.transforms import PerceptionStatus, visible_face
from pharmapick.sim.catalogue import Catalogue

__all__ = ["CodeIdentifier", "CodeRead", "CodeSpot", "ViewReads", "code_texture"]

SAME_SURFACE_M = 0.006
SAME_SURFACE_SHARE = 0.15
"""A code counts for a detection only where this share of its visible face lies within this depth of the code (m):
a code on a pack under a small pack whose mask bleeds onto it is not the small pack's (it would be lifted instead)."""
View = Callable[[int, int, int, int, int], np.ndarray]
"""``view(u0, v0, width, height, binning) -> uint8 RGB``: a window of the full sensor read at 1/binning of its
resolution (top-left pixel and size in binned pixels)."""


def code_texture(rgb: np.ndarray) -> np.ndarray:
    """Where the picture shows code-like texture (float32 [H, W], higher: more code-like), from the picture alone.

    At the picture's resolution a printed code is a few pixels of mottled, colourless grey in a white quiet zone:
    what a 3 x 3 median filter does not keep (it keeps flat panels and straight edges), averaged over 5 x 5, where
    no pixel near is coloured (label panels and stripes are) and several are mid-grey and colourless, weighted by
    their share."""
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    g = gray.astype(np.float32)
    chroma = rgb.max(2).astype(np.float32) - rgb.min(2)
    residual = cv2.blur(np.abs(g - cv2.medianBlur(gray, 3).astype(np.float32)), (5, 5))
    mid = ((g > 70) & (g < 225) & (chroma < 25)).astype(np.float32)
    greys = cv2.blur(mid, (5, 5)) * 25  # mid-grey colourless pixels of the 25 around
    gate = (cv2.dilate(chroma, np.ones((3, 3), np.uint8)) < 45) & (greys >= 7)
    return residual * gate * (greys / 25.0)  # the greyer, the likelier (a jagged dark edge on white has few)


@dataclass(frozen=True)
class CodeRead:
    """What identity says of one detection of a view: its index in the detections, the code read on its visible face
    (None: nothing decoded there, or not looked at), and the SKU that code names (``drug``: catalogue index, ``sku``:
    name; None without a code or for a GTIN the catalogue does not hold). ``source`` is ``"code"`` where a code was
    read, None otherwise (identity never comes from the picture's look or the detector's class)."""

    index: int
    code: PackCode | None
    drug: int | None = None
    sku: str | None = None
    source: str | None = None


@dataclass
class CodeSpot:
    """A located spot of code-like texture in a view (picture pixels) and, once its full-resolution window was
    decoded, the codes found there (each with its centre in picture pixels)."""

    u: float
    v: float
    score: float
    decoded: bool = False
    codes: list[tuple[PackCode, tuple[float, float]]] = field(default_factory=list)


@dataclass
class ViewReads:
    """The reads of one view (a picture of a scene): the spots located once on the picture and what each decoded.

    Kept by :class:`CodeIdentifier` for the view it last read: a request on the same picture decodes nothing new; a
    picture that differs only where something moved (a pack picked from a tote that stays) keeps the spots and codes
    of the regions that did not change and locates and decodes anew only in the changed ones."""

    key: bytes
    """The camera (K, extrinsics), picture size and scene token the view was read with: another one reads anew."""
    gray: np.ndarray
    """The picture in grey (float32), to find what changed in the next one."""
    depth: np.ndarray
    spots: list[CodeSpot]
    rgb_bytes: bytes = b""
    """The picture itself: the same one again is the same view."""
    alone: set = field(default_factory=set)
    """The detections (boxes) read alone in this view (:attr:`CodeIdentifier.alone_share`)."""
    whole: set = field(default_factory=set)
    """The boxes whose whole window was read alone, in this view or an earlier one of the scene where the picture did
    not change around them (:meth:`CodeIdentifier.read_view` reads it once a scene)."""
    windows: int = 0
    """Full-resolution windows decoded for this view so far (a cache hit adds none)."""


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
        scene_token: Callable[[], object] | None = None,
    ):
        self.view, self.scale, self.catalogue, self.today = view, int(scale), catalogue, str(today)
        self.margin_px, self.size_slack, self.max_reads = float(margin_px), float(size_slack), int(max_reads)
        self.locate_factor = 3
        """The locating pass reads the window at 1/this of the full resolution."""
        self.code_side_m = float(code_side_m)
        """The largest printed code expected (m, quiet zone included: GS1 modules of at most ~0.55 mm)."""
        self.code_px = 64
        """A code's side on the full sensor (pixels; set per frame from its depth): the locating pass's square."""
        self.spots = 3
        """Located spots tried per pack, best first (:meth:`read_view`)."""
        self.spots_alone = 2
        """The same for :meth:`read` (a pack read alone, from its own binned window)."""
        self.scene_token = scene_token
        """Says which scene the camera looks at (a new tote: a new token); the view's reads are kept while it and the
        camera stay the same. None: only the picture says."""
        self.spot_threshold = 10.0
        """The least :func:`code_texture` of a located spot."""
        self.change_levels = 24.0
        """A picture pixel changed when its grey level (3 x 3 mean) moved by more than this, or its depth by more
        than :attr:`change_m`, since the view was read."""
        self.change_m = 0.005
        self.window_codes, self.window_spread = 1.3, 4.0
        """A spot's full-resolution window: this many codes' sides, and this many picture pixels more (a located
        spot's centre lies within ~1.5 picture pixels of the code's)."""
        self.group_px = 6.0
        """A detection's spots this close (picture pixels, each way) are read in one window."""
        self.alone_share = 0.9
        """A detection whose visible face covers this share of its box, and none of whose spots decoded, is read
        alone (:meth:`read`: its binned window, :attr:`spots_alone` spots, the whole window; once a view, the whole
        window once a scene where the picture did not change around it; 0: never)."""
        self.graspable_first = False
        """Among the packs of the requested SKU's earliest unexpired lot whose code reads, choose the one whose visible
        face the cup takes best (:mod:`~pharmapick.perception.graspability`: a face it takes, free, level) instead of
        the first detected; FEFO decides between lots either way. Off: measured on 2,000 held-out shifted tote
        episodes of one checkpoint (docs/stock.md section 2), it fulfilled 0.728 of the requests against 0.764 (and
        0.736 where a later lot's level face could also win over an earlier one judged not to take the cup, with FEFO
        0.922 against 0.967): picking the easy packs of a lot first leaves the hard ones to the order's later
        requests (code_unread 78 -> 96, not_lifted 285 -> 322)."""
        self.same_box_px = 2.0
        """An unmoved pack's box in the next picture of the scene lies within this of its last one (picture pixels;
        its sides within 1.5 times this)."""
        self._focal: float | None = None
        self.last_reads: list[CodeRead] = []
        """What identity said of each detection of the last request (index order: every detection, read or not)."""
        self.last_view: ViewReads | None = None
        """The reads of the last view (kept: see :class:`ViewReads`)."""
        self.last_windows = 0
        """Full-resolution windows the last request decoded (0: all its reads came from the kept view)."""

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
        window is not this pack's), or None: the pack read alone, as the reader did before :meth:`read_view`.

        Two passes, as code readers locate before they decode: the window at 1/:attr:`locate_factor` of the full
        resolution shows where code-like texture is (dense edges in both directions over a code-sized square); each
        of the best :attr:`spots_alone` spots is then read from a small full-resolution window around it. When none
        decodes, the whole window is read at full resolution."""
        found = self._read_alone(det, shape, face, whole=True)
        return None if found is None else found[0]

    def _read_alone(
        self, det: Detection, shape: tuple[int, int], face: np.ndarray | None, whole: bool
    ) -> tuple[PackCode, tuple[float, float]] | None:
        """:meth:`read` with the code's centre (picture pixels); ``whole``: the whole window last."""
        u0, v0, w, h = self.window(det, shape)
        f = self.locate_factor
        box = self._corners(det)
        coarse = self.view(u0 // f, v0 // f, max(1, -(-w // f)), max(1, -(-h // f)), f)
        self.last_windows += 1
        for cu, cv in self._code_spots(cv2.cvtColor(coarse, cv2.COLOR_RGB2GRAY)):
            side = int(round(1.8 * self.code_px))
            fu, fv = u0 - u0 % f + cu * f - side // 2, v0 - v0 % f + cv * f - side // 2
            found = self._own(self.view(fu, fv, side, side, 1), fu, fv, box, face)
            self.last_windows += 1
            if found is not None:
                return found
        if not whole:
            return None
        # Nothing located decoded: read the whole window at full resolution once (slower, rarely needed).
        self.last_windows += 1
        return self._own(self.view(u0, v0, w, h, 1), u0, v0, box, face)

    def _own(
        self, rgb: np.ndarray, u0: int, v0: int, box: np.ndarray, face: np.ndarray | None
    ) -> tuple[PackCode, tuple[float, float]] | None:
        """The first code decoded in a full-resolution window (top-left (u0, v0) on the sensor) whose centre lies on
        ``face`` (or inside ``box`` without one; picture pixels), with that centre, or None."""
        for code, (x, y) in read_codes_at(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)):
            u, v = (u0 + x + 0.5) / self.scale - 0.5, (v0 + y + 0.5) / self.scale - 0.5  # sensor -> picture pixels
            if face is not None:
                H, W = face.shape
                iu, iv = int(round(u)), int(round(v))
                if 0 <= iv < H and 0 <= iu < W and face[max(0, iv - 1) : iv + 2, max(0, iu - 1) : iu + 2].any():
                    return code, (u, v)
            elif cv2.pointPolygonTest(box, (float(u), float(v)), False) >= 0:
                return code, (u, v)
        return None

    def _code_spots(self, gray: np.ndarray) -> list[tuple[int, int]]:
        """Up to :attr:`spots_alone` centres (coarse pixels) of code-sized squares of dense edges, best first."""
        g = gray.astype(np.float32)
        gx, gy = np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)), np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1))
        k = max(3, int(self.code_px // self.locate_factor))
        # both directions: a straight label edge is strong in one only
        energy = cv2.boxFilter(np.minimum(gx, gy), -1, (k, k), normalize=True)
        spots = []
        for _ in range(self.spots_alone):
            v, u = np.unravel_index(int(np.argmax(energy)), energy.shape)
            if energy[v, u] <= 1.0:
                break
            spots.append((int(u), int(v)))
            energy[max(0, v - k) : v + k + 1, max(0, u - k) : u + k + 1] = 0.0
        return spots

    # -- one pass over the view ------------------------------------------------------------------------------------

    def view_reads(self, frame: Frame) -> ViewReads:
        """The reads of ``frame``'s view: the kept ones when it is the view last read (the same picture: nothing to
        locate or decode), those of its unchanged regions when only parts of the picture changed, else new ones. The
        spots are located once, on the picture (:func:`code_texture`, local maxima above :attr:`spot_threshold`)."""
        key = b"".join(np.ascontiguousarray(x).tobytes() for x in (frame.K, frame.T_world_cam) if x is not None)
        key += bytes(str(frame.depth.shape), "ascii")
        if self.scene_token is not None:
            key += bytes(repr(self.scene_token()), "utf-8")
        rgb_bytes = np.ascontiguousarray(frame.rgb).tobytes()
        old = self.last_view
        if old is not None and old.key == key and old.rgb_bytes == rgb_bytes:
            return old
        gray = cv2.blur(cv2.cvtColor(np.ascontiguousarray(frame.rgb), cv2.COLOR_RGB2GRAY).astype(np.float32), (3, 3))
        depth = np.nan_to_num(np.asarray(frame.depth, np.float32))
        spots = self._locate(frame.rgb)
        if old is not None and old.key == key:
            changed = np.abs(gray - old.gray) > self.change_levels
            now_m, was_m = cv2.medianBlur(depth, 3), cv2.medianBlur(old.depth, 3)
            changed |= (np.abs(now_m - was_m) > self.change_m) & (now_m > 0) & (was_m > 0)  # a dropout is no change
            # a change is an area: lines one or two pixels wide are the camera's sub-pixel shake along edges
            changed = cv2.morphologyEx(changed.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            r = max(2, int(np.ceil(self.code_px / self.scale / 2)) + 2)  # a code's reach (picture pixels)
            changed = cv2.dilate(changed, np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)
            H, W = changed.shape

            def still(u: float, v: float) -> bool:
                return not changed[int(np.clip(round(v), 0, H - 1)), int(np.clip(round(u), 0, W - 1))]

            kept = [s for s in old.spots if still(s.u, s.v)]
            spots = kept + [s for s in spots if not still(s.u, s.v)]
            alone = {box for box in old.alone if still(box[0], box[1])}  # (cx, cy, ...): packs read alone, unmoved
            whole = {box for box in old.whole if still(box[0], box[1])}
        else:
            alone, whole = set(), set()
        view = ViewReads(key, gray, depth, spots, rgb_bytes, alone=alone, whole=whole)
        self.last_view = view
        return view

    def _locate(self, rgb: np.ndarray) -> list[CodeSpot]:
        """The spots of code-like texture in the picture, best first."""
        texture = code_texture(rgb)
        peaks = (texture == cv2.dilate(texture, np.ones((5, 5), np.uint8))) & (texture > self.spot_threshold)
        vs, us = np.nonzero(peaks)
        order = np.argsort(-texture[vs, us], kind="stable")
        # the spot's centre: the texture's centroid within 3 pixels of its peak (~0.5 px from the code's)
        H, W = texture.shape
        mass = cv2.boxFilter(texture, -1, (7, 7), normalize=False, borderType=cv2.BORDER_CONSTANT)
        xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        mu = cv2.boxFilter(texture * xs, -1, (7, 7), normalize=False, borderType=cv2.BORDER_CONSTANT)
        mv = cv2.boxFilter(texture * ys, -1, (7, 7), normalize=False, borderType=cv2.BORDER_CONSTANT)
        vs, us = vs[order], us[order]
        m = mass[vs, us]
        spots = [
            CodeSpot(float(u), float(v), float(t))
            for u, v, t in zip(mu[vs, us] / m, mv[vs, us] / m, texture[vs, us], strict=True)
        ]
        return spots

    def decode(self, view: ViewReads, spots: list[CodeSpot]) -> None:
        """Read one small full-resolution window around ``spots`` (near one another: a code's side and the spots'
        uncertainty around them) and keep what it decodes in each of them (once: a decoded spot is not read again)."""
        spots = [p for p in spots if not p.decoded]
        if not spots:
            return
        s = self.scale
        reach = self.window_codes * max(self._code_px_at(view, p) for p in spots) + self.window_spread * s
        us = [(p.u + 0.5) * s - 0.5 for p in spots]
        vs = [(p.v + 0.5) * s - 0.5 for p in spots]
        fu, fv = int(round(min(us) - reach / 2)), int(round(min(vs) - reach / 2))
        w, h = int(round(max(us) - min(us) + reach)), int(round(max(vs) - min(vs) + reach))
        gray = cv2.cvtColor(self.view(fu, fv, w, h, 1), cv2.COLOR_RGB2GRAY)
        # a light blur as a second try: it joins the jagged module edges of a code seen at a slant
        found = read_codes_at(gray) or read_codes_at(cv2.GaussianBlur(gray, (3, 3), 0))
        codes = [(code, ((fu + x + 0.5) / s - 0.5, (fv + y + 0.5) / s - 0.5)) for code, (x, y) in found]
        for p in spots:
            p.codes, p.decoded = list(codes), True
        view.windows += 1
        self.last_windows += 1

    def _groups(self, spots: list[CodeSpot]) -> list[list[CodeSpot]]:
        """A detection's spots (best first) as the windows that read them: each spot with the later ones within
        :attr:`group_px` picture pixels of it (one window a little larger costs less than two)."""
        left, out = list(spots), []
        while left:
            first = left.pop(0)
            near = [p for p in left if max(abs(p.u - first.u), abs(p.v - first.v)) <= self.group_px]
            left = [p for p in left if p not in near]
            out.append([first, *near])
        return out

    def _code_px_at(self, view: ViewReads, spot: CodeSpot) -> float:
        """A code's side on the full sensor at the spot's depth (the scene's median without one)."""
        H, W = view.depth.shape
        z = float(view.depth[int(np.clip(round(spot.v), 0, H - 1)), int(np.clip(round(spot.u), 0, W - 1))])
        if self._focal is None or not np.isfinite(z) or z <= 0:
            return float(self.code_px)
        return self.code_side_m * self._focal * self.scale / z

    @staticmethod
    def _search_mask(det: Detection, face: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
        """Where a detection's code may be located: its visible face (or box) less a one-pixel rim (its edges)."""
        if face is None:
            face = np.zeros(shape, np.uint8)
            cv2.fillConvexPoly(face, np.round(CodeIdentifier._corners(det)).astype(np.int32), 1)
        return cv2.erode(np.asarray(face, np.uint8), np.ones((3, 3), np.uint8)).astype(bool)

    @staticmethod
    def _holds(det: Detection, face: np.ndarray | None, u: float, v: float) -> bool:
        """Whether a code centred at picture pixel (u, v) lies on the detection's visible face (or in its box)."""
        if face is None:
            return cv2.pointPolygonTest(CodeIdentifier._corners(det), (float(u), float(v)), False) >= 0
        H, W = face.shape
        iu, iv = int(round(u)), int(round(v))
        return 0 <= iv < H and 0 <= iu < W and bool(face[max(0, iv - 1) : iv + 2, max(0, iu - 1) : iu + 2].any())

    @staticmethod
    def _on_surface(frame: Frame, face: np.ndarray | None, u: float, v: float) -> bool:
        """Whether a code centred at (u, v) is printed on the face's own surface, not on a pack below or above it
        that the face's mask bleeds onto: at least :data:`SAME_SURFACE_SHARE` of the face's pixels lie within
        :data:`SAME_SURFACE_M` of the code's depth (a tilted face still has that share near any of its points)."""
        if face is None or not face.any():
            return True
        H, W = face.shape
        iu, iv = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
        around = frame.depth[max(0, iv - 1) : iv + 2, max(0, iu - 1) : iu + 2]
        around = around[np.isfinite(around) & (around > 0)]
        z = frame.depth[face]
        z = z[np.isfinite(z) & (z > 0)]
        if not around.size or not z.size:
            return True
        near = np.abs(z - float(np.median(around))) <= SAME_SURFACE_M
        return float(near.mean()) >= SAME_SURFACE_SHARE

    def read_view(
        self, frame: Frame, dets: list[Detection], indices: list[int] | None = None, alone: set[int] | None = None
    ) -> list[CodeRead]:
        """What identity says of each detection (:class:`CodeRead`, index order), reading codes in one pass over the
        view: the spots located on the picture are decoded best first, each at most once, until each detection of
        ``indices`` (all when None) holds a code on its visible face or has had :attr:`spots` of its own spots read;
        every code decoded counts for the detection whose visible face holds its centre (a neighbour's code read in a
        window is that neighbour's). What was decoded is kept with the view (:meth:`view_reads`). Only the detections of
        ``alone`` (all when None) may be read alone (:attr:`alone_share`)."""
        self._set_code_px(frame)
        shape = frame.depth.shape[:2]
        view = self.view_reads(frame)
        faces = [visible_face(frame, d) for d in dets]
        todo = range(len(dets)) if indices is None else indices
        codes: dict[int, PackCode] = {}

        def assign(spot: CodeSpot) -> None:
            for code, (u, v) in spot.codes:
                owners = [
                    i
                    for i, d in enumerate(dets)
                    if i not in codes and self._holds(d, faces[i], u, v) and self._on_surface(frame, faces[i], u, v)
                ]
                if owners:
                    best = min(owners, key=lambda i: (dets[i].cx - u) ** 2 + (dets[i].cy - v) ** 2)
                    codes[best] = code

        for spot in view.spots:
            if spot.decoded:
                assign(spot)
        for i in todo:
            if i in codes:
                continue
            mask = self._search_mask(dets[i], faces[i], shape)
            H, W = shape
            own = [s for s in view.spots if mask[min(H - 1, int(s.v)), min(W - 1, int(s.u))]]
            for group in self._groups(own[: self.spots]):
                if not all(p.decoded for p in group):
                    self.decode(view, group)
                    assign(group[0])
                if i in codes:
                    break
            if i not in codes and faces[i] is not None and self.alone_share > 0 and (alone is None or i in alone):
                # A face seen whole shows its code: where no spot of it decoded, read the pack alone (once a view).
                key = tuple(np.round(dets[i].box, 1).tolist())
                if key not in view.alone and faces[i].sum() >= self.alone_share * dets[i].w * dets[i].h:
                    view.alone.add(key)
                    before = self.last_windows
                    # its whole window at most once a scene (where the picture did not change around it): retried
                    # under the next picture's noise its located spots decode now and then, the whole window barely
                    whole = not self._read_whole_before(view, key)
                    if whole:
                        view.whole.add(key)
                    found = self._read_alone(dets[i], shape, faces[i], whole=whole)
                    view.windows += self.last_windows - before
                    if found is not None:
                        spot = CodeSpot(*found[1], 0.0, True, [found])
                        view.spots.append(spot)
                        assign(spot)
        reads = []
        for i in range(len(dets)):
            code = codes.get(i)
            drug = None if code is None else self.catalogue.by_gtin(code.gtin)
            sku = None if drug is None else self.catalogue[drug].name
            reads.append(CodeRead(i, code, drug, sku, None if code is None else "code"))
        return reads

    def _read_whole_before(self, view: ViewReads, box: tuple[float, ...]) -> bool:
        """Whether the whole window of a pack at ``box`` (cx, cy, w, h, theta) was read in this view or an earlier one
        of the scene where the picture did not change around it: the same pack is detected a little differently in
        each picture (the sensor's noise), so a box counts as the same within :attr:`same_box_px`."""
        tol, size = self.same_box_px, sorted(box[2:4])
        return any(
            abs(old[0] - box[0]) <= tol
            and abs(old[1] - box[1]) <= tol
            and all(abs(a - b) <= 1.5 * tol for a, b in zip(sorted(old[2:4]), size, strict=True))
            for old in view.whole
        )

    def grades(self, frame: Frame, dets: list[Detection], indices: list[int]) -> dict[int, FaceGrade]:
        """What the cup can make of the visible faces of detections ``indices`` (:func:`grade_face`), what lies on
        each from the detections' masks and the depth (:func:`~pharmapick.perception.stacking.lying_on`)."""
        table = frame.table_depth()
        height = height_above_table(frame.depth, table) if table is not None else None
        covers = lying_on(dets, height, frame.depth.shape[:2])
        return {
            i: grade_face(visible_face(frame, dets[i]), frame.depth, frame.K, frame.T_world_cam, bool(covers[i].on))
            for i in indices
        }

    def _set_code_px(self, frame: Frame) -> None:
        """The code's size on the full sensor, at the scene's median depth."""
        self._focal = None if frame.K is None else float(frame.K[0, 0])
        if frame.K is not None:
            z = frame.depth[np.isfinite(frame.depth) & (frame.depth > 0)]
            if z.size:
                self.code_px = int(np.ceil(self.code_side_m * float(frame.K[0, 0]) * self.scale / float(np.median(z))))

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

    def _side_face(self, det: Detection, frame: Frame, drug: int) -> bool:
        """The detection's footprint fits a side face of the requested SKU (length or width by height) better than
        its top: a pack standing on its side, whose codes (top and bottom) no camera above sees."""
        if frame.K is None:
            return False
        H, W = frame.depth.shape[:2]
        z = float(frame.depth[int(np.clip(round(det.cy), 0, H - 1)), int(np.clip(round(det.cx), 0, W - 1))])
        if not np.isfinite(z) or z <= 0:
            return False
        f = float(frame.K[0, 0])
        a, b = max(det.w, det.h) * z / f, min(det.w, det.h) * z / f
        length, width, height = self.catalogue[drug].size_m

        def miss(p: float, q: float) -> float:
            return abs(a - max(p, q)) + abs(b - min(p, q))

        return min(miss(length, height), miss(width, height)) < miss(length, width)

    def __call__(self, frame: Frame, dets: list[Detection], drug: int) -> tuple[Detection | None, int]:
        """(the detection to pick, status): FEFO among the packs whose code reads as ``drug``'s GTIN. The codes come
        from one pass over the view (:meth:`read_view`, for the detections whose footprint fits the SKU, largest
        first, at most :attr:`max_reads`); :attr:`last_reads` says what identity made of every detection."""
        gtin = self.catalogue[drug].gtin.zfill(14)
        self.last_windows = 0
        order = sorted(
            (i for i, d in enumerate(dets) if self._plausible(d, frame, drug)), key=lambda i: -dets[i].w * dets[i].h
        )[: self.max_reads]
        alone = {i for i in order if not self._side_face(dets[i], frame, drug)}  # a side face shows no code
        self.last_reads = self.read_view(frame, dets, order, alone)
        reads = [self.last_reads[i] for i in order]
        mine = [r for r in reads if r.code is not None and r.code.gtin == gtin]
        fresh = [r for r in mine if not r.code.expired(self.today)]
        if fresh:
            best = min(fresh, key=lambda r: (r.code.expiry, r.index))
            lot = [r for r in fresh if r.code.expiry == best.code.expiry]
            if self.graspable_first and len(lot) > 1:  # packs of one expiry: the face the cup takes best
                grades = self.grades(frame, dets, [r.index for r in lot])
                best = min(lot, key=lambda r: (grades[r.index].order, r.index))
            return dets[best.index], PerceptionStatus.OK
        if mine:
            return None, PerceptionStatus.EXPIRED_ONLY
        return None, PerceptionStatus.CODE_UNREAD
