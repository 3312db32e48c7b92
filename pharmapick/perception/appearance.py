"""Identity by appearance: which SKU of a tote's manifest a detected pack most likely is, from its colours and size.

When no code of the requested SKU reads (:class:`~pharmapick.perception.codes.CodeIdentifier` returns
``CODE_UNREAD``: the code is covered, or the pack lies on its side), the packs in view can still be told apart by
what the warehouse system knows of the SKUs the tote holds (its manifest): each SKU's master data, its label art
(base, label-panel and stripe colours and where the panel and stripe sit on the top face) and its dimensions. This
module compares each detected pack with the manifest's references and says which SKU it most likely is, and whether
that guess is clearly better than every other SKU of the manifest. A guess never dispenses anything: the pack is
lifted, the interlock's scanner reads its code and the code decides (a mismatch is put back).

**References** (:class:`Reference`): from the master data only, never from the simulator's state. The label-art
image of a SKU (:func:`label_art_image`) is its top face drawn from the catalogue's art: the base colour, the label
panel (80% x 70% of the face), the stripe along it and the code patch near one end. Its palette (base, label, stripe
and the code's grey) is what a face is matched against; each colour's share of the face is kept with it but not
scored (the label art's variants move and resize the panel: ``randomization.label_variants``), nor is the layout.

**Matching** (:meth:`AppearanceMatcher.match`, :meth:`AppearanceMatcher.rank`). A pack's visible face (its mask cut
to the detection's box, less the pixels on the table; the box without a mask) is summarised as quantised colours
with their pixel counts, one pixel in from its edge, and its geometry: the box sides at the depth under the face
through K, the face's height above the table and its plane's tilt. For each manifest SKU the cost is

- *colour*: each colour's distance to the nearest colour of the SKU's palette under the frame's light (RGB: the
  residual after a brightness factor, plus the factor's log, so side faces and tilted packs may be darker), capped so
  a few stray pixels (a neighbour's edge) cannot decide, averaged over the face; the code's grey may have any
  brightness between its black and white, and a face mostly of grey that no other colour of the SKU explains costs
  more (every SKU's code patch is small);
- *size*: a box larger than the SKU's top face (beyond the box's error and the side face a tilted pack shows) costs,
  and so does a smaller one where the face fills its box (a whole face; foreshortened by its tilt); a face lower above
  the table than the SKU is high costs (a pack lying flat is as high as its height, one on others higher).

The frame's light (:meth:`AppearanceMatcher.illuminant`: a gain per channel, what light level, colour temperature,
exposure and white balance make of a printed colour) is estimated from all the frame's packs against the manifest, a
white balance against the colours the packs must have: the gain under which the manifest explains the packs best
(a brightness scan, then a coordinate descent on the log gain). The score of a guess is its *margin*: the cost of
the second-best manifest SKU minus the best's; a guess is accepted only when the margin is at least
:attr:`AppearanceMatcher.accept_margin` and its cost at most :attr:`AppearanceMatcher.max_cost`, calibrated on
rendered tote frames of the train split under ``randomization=standard`` (docs/stock.md, "Identity by appearance").

``python -m pharmapick.bench appearance --scene tote --split heldout --episodes N --randomization shifted --json``
reports the accuracy on rendered tote frames (the benchmark builds the env; this module needs only a frame).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pharmapick.perception.detectors import Detection, Frame
from pharmapick.perception.transforms import visible_face
from pharmapick.sim.catalogue import Catalogue, DrugSpec

__all__ = ["AppearanceMatcher", "Match", "Reference", "label_art_image"]

LABEL_FRAC = (0.80, 0.70)
"""The label panel's half sizes as fractions of the top face's (master data: the catalogue's own art)."""
STRIPE_FRAC = (0.85, 0.07)
STRIPE_Y = 0.84
"""The stripe's half sizes and its centre's offset along the face's width (fractions of the half sizes)."""
CODE_SIDE_M = 0.0165
"""The printed DataMatrix with its quiet zone (m; smaller on a small face)."""
CODE_GREY = 0.75
"""The code patch's mean reflectance seen at the picture's resolution: white with ~1/4 of it black modules."""
_OFFSET = 0.01
"""The renderer's black level (RGB 0-1): a printed colour c shows as gain x c + this."""
_LEVELS = 16
"""Quantisation of a face's colours: levels per channel."""


@dataclass(frozen=True)
class Reference:
    """One manifest SKU's master data as the matcher uses it: catalogue index, top-face size (length >= width) and
    height (m), and the palette of its label art ([4, 3] linear RGB 0-1: base, label, stripe, code grey) with each
    colour's share of the top face."""

    index: int
    name: str
    size_m: tuple[float, float, float]
    palette: np.ndarray
    shares: np.ndarray

    @classmethod
    def from_drug(cls, index: int, drug: DrugSpec) -> Reference:
        """The reference of catalogue SKU ``index`` from its master data (shares from :func:`label_art_image`)."""
        art = label_art_image(drug, px_per_mm=2.0, labels=True)
        shares = np.bincount(art.ravel(), minlength=4)[:4].astype(np.float64)
        palette = np.array([drug.color, drug.label_color, drug.stripe_color, (CODE_GREY,) * 3], np.float64)
        L, W, H = sorted(drug.size_m[:2], reverse=True) + [drug.size_m[2]]
        return cls(int(index), drug.name, (float(L), float(W), float(H)), palette, shares / shares.sum())


def label_art_image(drug: DrugSpec, px_per_mm: float = 2.0, labels: bool = False) -> np.ndarray:
    """The SKU's top face as its master data draws it: uint8 RGB [width px, length px, 3] (length along x), or with
    ``labels`` the region of each pixel (0 base, 1 label, 2 stripe, 3 code). Layout as the pack is printed
    (:class:`~pharmapick.sim.models.DrugBox`): the label panel centred, the stripe near the +y side, the code near
    the +x end."""
    L, W = sorted(drug.size_mm[:2], reverse=True)
    nx, ny = max(4, int(round(L * px_per_mm))), max(4, int(round(W * px_per_mm)))
    x = (np.arange(nx) + 0.5) / nx * 2 - 1  # -1 .. 1 along the length
    y = (np.arange(ny) + 0.5) / ny * 2 - 1
    X, Y = np.meshgrid(x, y)
    region = np.zeros((ny, nx), np.uint8)
    region[(np.abs(X) <= LABEL_FRAC[0]) & (np.abs(Y) <= LABEL_FRAC[1])] = 1
    region[(np.abs(X) <= STRIPE_FRAC[0]) & (np.abs(Y - STRIPE_Y) <= STRIPE_FRAC[1])] = 2
    hx, hy = L / 2000.0, W / 2000.0
    half = CODE_SIDE_M / 2 * min(1.0, 0.9 * hx / (CODE_SIDE_M / 2), 0.84 * hy / (CODE_SIDE_M / 2))
    cx = max(0.0, hx - half - min(0.004, 0.1 * hx))
    code = (np.abs(X * hx - cx) <= half) & (np.abs(Y * hy) <= half)
    region[code] = 3
    if labels:
        return region
    palette = np.array([drug.color, drug.label_color, drug.stripe_color, (CODE_GREY,) * 3])
    return np.round(palette[region] * 255).astype(np.uint8)


@dataclass(frozen=True)
class Match:
    """One detection against the manifest: the best SKU (catalogue index), the costs of every manifest SKU (in
    manifest order), the margin (second-best cost minus the best's) and whether the guess is accepted."""

    sku: int
    costs: np.ndarray
    margin: float
    accepted: bool


@dataclass
class _Face:
    """What a detection shows: its quantised colours [n, 3] (0-1) and their pixel counts, its box sides (long,
    short; m), its height above the table (m; nan unknown), how much of its box the face fills and how far the
    face's plane is tilted (rad, from the depth under it)."""

    colours: np.ndarray
    weights: np.ndarray
    sides_m: np.ndarray | None
    height_m: float
    fill: float
    tilt: float = 0.0


class AppearanceMatcher:
    """Which manifest SKU a detected pack is, by its label art's colours and its size (see the module docstring).

    ``manifest``: the catalogue indices of the SKUs the tote holds (repeats are ignored). The costs' weights and the
    acceptance rule are attributes; :attr:`accept_margin` and :attr:`max_cost` were calibrated on the train split's
    tote frames under ``randomization=standard``.
    """

    def __init__(
        self, catalogue: Catalogue, manifest: Sequence[int], accept_margin: float = 0.5, max_cost: float = 1.5
    ):
        idx = list(dict.fromkeys(int(i) for i in manifest))
        if not idx:
            raise ValueError("the manifest is empty: an appearance match needs the SKUs the tote holds")
        for i in idx:
            if not 0 <= i < len(catalogue):
                raise ValueError(f"manifest SKU {i} is not in the catalogue (0..{len(catalogue) - 1})")
        self.catalogue = catalogue
        self.references = [Reference.from_drug(i, catalogue[i]) for i in idx]
        self.manifest = np.array(idx, np.int64)
        self.accept_margin, self.max_cost = float(accept_margin), float(max_cost)
        self.alone_margin = 1.25
        """The margin a guess needs when the frame's light was not estimated (:meth:`illuminant`) and comes from
        the matched pack alone (calibrated as :attr:`accept_margin`)."""
        self.colour_sigma = 0.08
        """Colour tolerance (RGB 0-1, the norm of the residual after the brightness factor): the label art's shade
        variants, mixed pixels and the sensor's noise."""
        self.bright_sigma = 0.35
        """Brightness tolerance (log of the factor): shading of side faces and tilted packs, lamps."""
        self.bright_range = (0.45, 1.6)
        """The brightness factor a colour may have against the SKU's under the frame's light."""
        self.code_range = (0.3, 1.1)
        """The code patch's brightness against white under the frame's light (its modules mix at this resolution)."""
        self.cap = 2.5
        """A colour's cost is at most this (stray pixels: a neighbour's edge, mixed pixels)."""
        self.code_cost = 0.3
        """Added to a colour matched as the code's grey; a face mostly grey costs :attr:`grey_weight` x the excess."""
        self.grey_share = 0.15
        self.grey_weight = 2.0
        self.size_tol_m = 0.008
        """Box error allowed either way (m; ~3 pixels at the tote camera's 2.6 mm per pixel)."""
        self.size_weight = 4.0
        self.height_tol_m = 0.008
        self.height_weight = 20.0
        """Cost per metre a face lies lower above the table than the SKU's height (beyond the tolerance)."""
        self.gain_colours = 12
        """Colours per face (the most frequent) the light's estimate compares."""
        self.min_height_m = 0.006
        """Pixels lower than this above the table are not a pack's face (the smallest side is 10 mm)."""
        self.erode_px = 1
        """The face's colours are taken this far (pixels) inside its mask's edge (mixed pixels at a pack's rim)."""
        self.min_px = 12
        """Faces with fewer pixels are not matched (None)."""
        pal = np.stack([r.palette for r in self.references])  # [S, 4, 3]
        self._palette = pal
        self._sizes = np.array([r.size_m for r in self.references])  # [S, 3]
        self._gain_key: tuple | None = None
        self._table_key: tuple | None = None
        self._table: np.ndarray | None = None
        self._faces: dict[tuple, _Face] = {}
        self._gain = np.ones(3)
        self.last_costs: dict[int, np.ndarray] = {}
        """:meth:`rank`'s costs of each detection it matched (detection index -> [S], manifest order)."""

    # ------------------------------------------------------------------------------------------ faces
    def _face(self, frame: Frame, det: Detection, mask: np.ndarray | None) -> _Face | None:
        H, W = frame.rgb.shape[:2]
        box = cv2.boxPoints(((det.cx, det.cy), (det.w, det.h), float(np.degrees(det.theta)))).astype(np.float32)
        poly = np.zeros((H, W), np.uint8)
        cv2.fillPoly(poly, [np.round(box).astype(np.int32)], 1)
        m = poly.astype(bool)
        if mask is not None:  # a face lies inside its box: a coarse mask (the learned detector's cells) is cut to it
            m = np.asarray(mask, bool).reshape(H, W) & m
        depth = frame.depth.reshape(H, W)
        table = self._table_depth(frame)
        if table is not None:  # the table between packs (a coarse mask's edge) is no pack: packs stand >= 10 mm
            low = np.isfinite(table) & (depth > 0) & (table - depth < self.min_height_m)
            if (m & ~low).sum() >= self.min_px:
                m = m & ~low
        n_face = int(m.sum())
        if n_face < self.min_px:
            return None
        k = self.erode_px * 2 + 1
        inner = cv2.erode(m.view(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
        sel = inner if inner.sum() >= max(self.min_px, 0.3 * n_face) else m
        px = frame.rgb[sel]
        q = (px.astype(np.int32) * _LEVELS) // 256
        key = (q[:, 0] * _LEVELS + q[:, 1]) * _LEVELS + q[:, 2]
        keys, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
        sums = np.zeros((len(keys), 3))
        np.add.at(sums, inv.ravel(), px.astype(np.float64))
        colours = sums / counts[:, None] / 255.0
        sides, height = None, float("nan")
        z = depth[m]
        z = z[np.isfinite(z) & (z > 0)]
        tilt = 0.0
        if frame.K is not None and z.size:
            zf = float(np.median(z))
            f = float(frame.K[0, 0])
            sides = np.array([max(det.w, det.h), min(det.w, det.h)]) * zf / f
            vv, uu = np.nonzero(sel)
            zz = depth[vv, uu]
            ok = np.isfinite(zz) & (zz > 0)
            if ok.sum() >= 8:  # the face's plane: how far it is tilted (a leaning pack's face shows foreshortened)
                x = (uu[ok] - float(frame.K[0, 2])) * zz[ok] / f
                y = (vv[ok] - float(frame.K[1, 2])) * zz[ok] / f
                A = np.stack([x, y, np.ones_like(x)], 1)
                (a, b, _), *_ = np.linalg.lstsq(A, zz[ok], rcond=None)
                tilt = float(np.arctan(np.hypot(a, b)))
            if table is not None:
                t = table.reshape(H, W)[m]
                ok = np.isfinite(t) & (depth[m] > 0)
                if ok.sum() >= 3:
                    height = float(np.median(t[ok] - depth[m][ok]))
        fill = n_face / max(float(det.w * det.h), 1.0)
        return _Face(colours, counts.astype(np.float64), sides, height, float(min(fill, 1.0)), tilt)

    def _table_depth(self, frame: Frame) -> np.ndarray | None:
        """The table's depth map of this frame (geometry: K, T and the table's height; kept for the frame)."""
        if frame.T_world_cam is None or frame.table_height is None or frame.K is None:
            return None
        key = (frame.rgb.shape, frame.K.tobytes(), frame.T_world_cam.tobytes(), float(frame.table_height))
        if self._table_key != key:
            self._table_key, self._table = key, frame.table_depth()
        return self._table

    # ------------------------------------------------------------------------------------------ costs
    def _colour_costs(self, face: _Face, gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cost per manifest SKU [S], the palette entry each colour matched [S, n])."""
        sigma = np.full(len(face.colours), self._sigma(face))
        costs, best = self._costs_of(face.colours, face.weights / face.weights.sum(), np.array([0]), sigma, gain)
        return costs[:, 0], best

    def _sigma(self, face: _Face) -> float:
        """The colour tolerance of a face."""
        return self.colour_sigma

    def _costs_of(
        self, colours: np.ndarray, weights: np.ndarray, starts: np.ndarray, sigma: np.ndarray, gain: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Colour costs [S, F] of F faces whose colours [n, 3] (weights summing to 1 per face, tolerances [n])
        start at ``starts``, and the palette entry each colour matched [S, n]."""
        p = colours  # [n, 3]
        q = np.clip(self._palette * gain, 0.0, 1.0) + _OFFSET  # [S, 4, 3]
        q[:, 3] = np.clip(gain, 0.0, 1.0)  # the code: white under this light, its modules' black mixed in
        qq = (q * q).sum(-1)  # [S, 4]
        a = np.einsum("nc,skc->snk", p, q) / qq[:, None, :]  # [S, n, 4] brightness factor
        a = np.clip(a, 1e-3, None)
        code = np.clip(a[..., 3], *self.code_range)
        a = np.clip(a, self.bright_range[0], self.bright_range[1])
        a[..., 3] = code
        r = np.linalg.norm(p[None, :, None, :] - a[..., None] * q[:, None, :, :], axis=-1)  # [S, n, 4]
        r = r / sigma[None, :, None]
        d = np.sqrt(r**2 + (np.log(a) / self.bright_sigma) ** 2)
        d[..., 3] = r[..., 3] + self.code_cost
        d = np.minimum(d, self.cap)
        best = d.argmin(-1)  # [S, n]
        cost = d.min(-1)
        total = np.add.reduceat(cost * weights, starts, axis=1)
        # a face mostly of the code's grey that no colour of the SKU explains: every SKU's code patch is small
        grey = np.add.reduceat(((best == 3) & (d[..., :3].min(-1) > 1.0)) * weights, starts, axis=1)
        total = total + self.grey_weight * np.maximum(0.0, grey - self.grey_share)
        return total, best

    def _size_costs(self, face: _Face) -> np.ndarray:
        S = len(self.references)
        out = np.zeros(S)
        if face.sides_m is not None:
            ref = self._sizes[:, :2]
            c, s = np.cos(face.tilt), np.sin(face.tilt)
            # a tilted face shows foreshortened, and the silhouette takes in a side face up to the height x sin
            over = np.maximum(0.0, face.sides_m - ref - self._sizes[:, 2:] * s - self.size_tol_m) / ref
            under = np.maximum(0.0, ref * c - face.sides_m - self.size_tol_m) / ref
            out += self.size_weight * (over.sum(1) + face.fill**4 * under.sum(1))
        if np.isfinite(face.height_m):
            out += self.height_weight * np.maximum(0.0, self._sizes[:, 2] - face.height_m - self.height_tol_m)
        return out

    def _costs(self, face: _Face, gain: np.ndarray) -> np.ndarray:
        return self._colour_costs(face, gain)[0] + self._size_costs(face)

    # ------------------------------------------------------------------------------------------ light
    def illuminant(
        self,
        frame: Frame,
        dets: Sequence[Detection],
        masks: Sequence[np.ndarray | None] | None = None,
        known: dict[int, int] | None = None,
    ) -> np.ndarray:
        """The frame's light as a gain per channel [3] (observed = gain x printed colour), estimated from its packs
        against the manifest; kept for this frame (later :meth:`match` calls on it use it). ``known``: detection
        index -> catalogue index of packs whose SKU is known (their code read): those are matched to it alone."""
        masks = list(masks) if masks is not None else [visible_face(frame, d) for d in dets]
        faces = self._frame_faces(frame, dets, masks)
        where = {int(s): k for k, s in enumerate(self.manifest.tolist())}
        sku = [where.get(int((known or {}).get(i, -1)), -1) for i in range(len(dets))]
        keep = [i for i, f in enumerate(faces) if f is not None]
        gain = self._fit_gain([faces[i] for i in keep], [sku[i] for i in keep])
        self._gain_key, self._gain = _frame_key(frame), gain
        return gain

    def _frame_faces(self, frame: Frame, dets: Sequence[Detection], masks: Sequence[np.ndarray | None]):
        """The faces of a frame's detections, kept for the frame (a later :meth:`explain` of one reuses its)."""
        fk = _frame_key(frame)
        if self._gain_key != fk:
            self._faces = {}
        out = []
        for d, m in zip(dets, masks, strict=True):
            key = (fk, d, _mask_key(m))
            if key not in self._faces:
                self._faces[key] = self._face(frame, d, m)
            out.append(self._faces[key])
        return out

    def _fit_gain(self, faces: list[_Face], skus: Sequence[int] | None = None) -> np.ndarray:
        """The gain [3] under which the manifest explains the faces' colours best (a face of known SKU, ``skus``
        manifest positions or -1, by that SKU): a brightness scan, then a coordinate descent on the log gain
        (brightness and the red and blue balance)."""
        if not faces:
            return np.ones(3)
        skus = np.asarray(skus if skus is not None else [-1] * len(faces))
        known = np.flatnonzero(skus >= 0)
        cols, wts, starts, sig = [], [], [], []
        n = 0
        for f in faces:
            top = np.argsort(-f.weights)[: self.gain_colours]
            starts.append(n)
            sig.append(np.full(len(top), self._sigma(f)))
            cols.append(f.colours[top])
            wts.append(f.weights[top] / f.weights[top].sum())
            n += len(top)
        colours, weights, starts, sigma = (
            np.concatenate(cols),
            np.concatenate(wts),
            np.array(starts),
            np.concatenate(sig),
        )

        def total(x):
            g = np.exp(x[0] + np.array([x[1], 0.0, x[2]]))
            costs = self._costs_of(colours, weights, starts, sigma, g)[0]  # [S, F]
            best = costs.min(0)
            best[known] = costs[skus[known], known]
            return float(best.sum())

        levels = np.linspace(np.log(0.5), np.log(1.7), 13)
        x = np.array([levels[int(np.argmin([total(np.array([b, 0.0, 0.0])) for b in levels]))], 0.0, 0.0])
        best = total(x)
        for step in (0.16, 0.08, 0.04, 0.02):
            moved = True
            while moved:
                moved = False
                for k in range(3):
                    for sign in (1.0, -1.0):
                        y = x.copy()
                        y[k] += sign * step
                        if abs(y[1]) > 0.7 or abs(y[2]) > 1.0:
                            continue
                        v = total(y)
                        if v < best - 1e-9:
                            x, best, moved = y, v, True
                            break
        return np.exp(x[0] + np.array([x[1], 0.0, x[2]]))

    def _gain_for(self, frame: Frame) -> np.ndarray | None:
        return self._gain if self._gain_key == _frame_key(frame) else None

    # ------------------------------------------------------------------------------------------ public
    def match(
        self, frame: Frame, detection: Detection, face_mask: np.ndarray | None = None
    ) -> tuple[int | None, float]:
        """(catalogue index of the manifest SKU this detection most likely is, or None when the guess is not clearly
        better than the others; the margin). ``face_mask`` [H, W] bool: the pack's visible face (the detection's box
        without one). The frame's light is the one :meth:`illuminant` or :meth:`rank` estimated for this frame, else
        estimated from this pack alone (then a guess needs :attr:`alone_margin`)."""
        m = self.explain(frame, detection, face_mask)
        if m is None:
            return None, 0.0
        return (m.sku if m.accepted else None), m.margin

    def explain(self, frame: Frame, detection: Detection, face_mask: np.ndarray | None = None) -> Match | None:
        """The whole comparison of one detection with the manifest (None: too few pixels of its face)."""
        gain = self._gain_for(frame)
        key = (_frame_key(frame), detection, _mask_key(face_mask))
        face = self._faces.get(key) if gain is not None else None
        if face is None:
            face = self._face(frame, detection, face_mask)
        if face is None:
            return None
        need = self.accept_margin
        if gain is None:  # the light from this pack alone: it bends towards the best SKU, so the bar is higher
            gain, need = self._fit_gain([face]), self.alone_margin
        return self._decide(self._costs(face, gain), need)

    def _decide(self, costs: np.ndarray, need: float) -> Match:
        order = np.argsort(costs)
        best = int(order[0])
        margin = float(costs[order[1]] - costs[best]) if len(order) > 1 else float("inf")
        ok = margin >= need and costs[best] <= self.max_cost
        return Match(int(self.manifest[best]), costs, min(margin, 1e6), bool(ok))

    def rank(
        self, frame: Frame, dets: Sequence[Detection], drug: int, masks: Sequence[np.ndarray | None] | None = None
    ) -> list[tuple[int, float]]:
        """Which detections most likely are catalogue SKU ``drug``: (detection index, score) for every detection
        matched, best first. The score is the cost of the best other manifest SKU minus ``drug``'s: positive where
        ``drug`` explains the pack best; at least :attr:`accept_margin` (and ``drug``'s cost at most
        :attr:`max_cost`) is an accepted guess (:meth:`accepted`). ``masks``: each detection's visible face (by
        default the detection's own ``visible_mask`` or the instance segmentation, else its box). A ``drug`` not in
        the manifest is a ValueError."""
        where = np.flatnonzero(self.manifest == int(drug))
        if not where.size:
            raise ValueError(f"SKU {drug} is not in the manifest ({self.manifest.tolist()})")
        s = int(where[0])
        masks = list(masks) if masks is not None else [visible_face(frame, d) for d in dets]
        if self._gain_for(frame) is None:
            self.illuminant(frame, dets, masks)
        gain = self._gain
        faces = self._frame_faces(frame, dets, masks)
        out = []
        self.last_costs = {}
        for i, f in enumerate(faces):
            if f is None:
                continue
            c = self._costs(f, gain)
            self.last_costs[i] = c
            others = np.delete(c, s)
            score = float(others.min() - c[s]) if others.size else float("inf")
            out.append((i, min(score, 1e6)))
        out.sort(key=lambda t: -t[1])
        return out

    def accepted(self, drug: int, index: int, score: float) -> bool:
        """Whether a :meth:`rank` entry (detection ``index``, ``score``) is an accepted guess of ``drug``."""
        s = int(np.flatnonzero(self.manifest == int(drug))[0])
        return score >= self.accept_margin and float(self.last_costs[index][s]) <= self.max_cost


def _mask_key(mask: np.ndarray | None) -> tuple | None:
    """A face mask's key by its content: an ``id`` would be reused by a later mask at a freed one's address (which
    made a covered face take the whole face's cached summary)."""
    if mask is None:
        return None
    m = np.asarray(mask, bool)
    return m.shape, np.packbits(m).tobytes()


def _frame_key(frame: Frame) -> tuple:
    return (id(frame.rgb), frame.rgb.shape, int(frame.rgb[::17, ::13].sum()))
