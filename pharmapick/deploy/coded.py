"""Coded stock on a camera frame: the sensor's windows and the tote's manifest, as :class:`GraspPlanner` takes them.

A policy trained on coded packs (``catalogue=generated``) identifies the requested pack by reading each detected
pack's GS1 DataMatrix from windows of the overhead camera's full-resolution sensor
(:class:`~pharmapick.perception.codes.CodeIdentifier`), never by the detector's class. A frame then comes with:

* the sensor: either the whole full-resolution image, ``hires`` uint8 [s*H, s*W, 3] RGB for the [H, W] picture
  (``scale`` = s sensor pixels per picture pixel per side; 13 for the simulated tote), which :class:`SensorImage`
  turns into the window callback, or the callback itself, ``view(u0, v0, width, height, binning) -> uint8 RGB``
  [height, width, 3] (a camera that reads out regions of interest: top-left pixel and size in binned pixels, read at
  1/binning of the full resolution), with its ``scale``;
* the tote's manifest: the SKUs it holds, each a name or a GTIN already in the policy's catalogue, or
  ``{"name", "gtin", "size_mm"}`` for a SKU it has never seen (its pack size, length >= width >= height mm, as a
  pharmacy measures it at intake: packs far larger or smaller than the requested SKU are not read); without a
  manifest the policy's own catalogue is the GTIN table;
* ``today``: the dispensing date (ISO ``YYYY-MM-DD``); among the packs whose code reads as the requested GTIN the
  one of the earliest expiry not before it is chosen (FEFO), an expired pack never.

:func:`tote_catalogue` resolves a manifest (JSON: ``{"today": ..., "skus": [...]}`` or the list alone).
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from pharmapick.gs1 import gtin_problem
from pharmapick.sim.catalogue import Catalogue, DrugSpec, Lot

__all__ = ["SensorImage", "View", "check_today", "tote_catalogue"]

View = Callable[[int, int, int, int, int], np.ndarray]
"""``view(u0, v0, width, height, binning) -> uint8 RGB [height, width, 3]``: a window of the full sensor."""
_PLACEHOLDER_LOT = Lot("MANIFEST", "9999-12-31")
"""A manifest SKU outside the policy's catalogue has no known lots: the code read from the pack gives its lot and
expiry (the identity catalogue's lots are never read)."""


class SensorImage:
    """The window callback over a full-resolution sensor image held in memory: ``SensorImage(hires, scale)(u0, v0,
    width, height, binning)`` is the window ``hires[v0*b : (v0+height)*b, u0*b : (u0+width)*b]`` averaged over
    ``binning`` x ``binning`` blocks (pixels beyond the sensor are black)."""

    def __init__(self, hires: np.ndarray, scale: int) -> None:
        self.image = np.ascontiguousarray(hires)
        self.scale = int(scale)

    def __call__(self, u0: int, v0: int, width: int, height: int, binning: int = 1) -> np.ndarray:
        b = max(1, int(binning))
        width, height = max(1, int(width)), max(1, int(height))
        x0, y0 = int(u0) * b, int(v0) * b
        out = np.zeros((height * b, width * b, 3), np.uint8)
        H, W = self.image.shape[:2]
        xa, ya, xb, yb = max(0, x0), max(0, y0), min(W, x0 + width * b), min(H, y0 + height * b)
        if xb > xa and yb > ya:
            out[ya - y0 : yb - y0, xa - x0 : xb - x0] = self.image[ya:yb, xa:xb]
        if b > 1:  # whole blocks: INTER_AREA is their mean
            out = cv2.resize(out, (width, height), interpolation=cv2.INTER_AREA)
        return out


def check_sensor(
    hires: np.ndarray | None, scale: int | float | None, view: View | None, picture: tuple[int, int]
) -> tuple[View, int]:
    """(the window callback, its scale) for a frame whose picture is ``picture`` = (H, W), from ``hires`` (its
    scale given or its size's ratio to the picture) or ``view`` (its scale given); anything else: a one-line
    ValueError."""
    if (hires is None) == (view is None):
        raise ValueError(
            "coded stock needs the full-resolution sensor: hires (the image, uint8 [s*H, s*W, 3]) or view (a "
            "window callback, with scale), not both"
        )
    H, W = picture
    if scale is not None:
        try:
            s = float(scale)
        except (TypeError, ValueError):
            raise ValueError(f"scale must be a whole number of sensor pixels per picture pixel: {scale!r}") from None
        if not (np.isfinite(s) and s >= 1 and s == int(s)):
            raise ValueError(f"scale must be a whole number >= 1 of sensor pixels per picture pixel, got {scale!r}")
        scale = int(s)
    if view is not None:
        if not callable(view):
            raise ValueError("view must be a callable view(u0, v0, width, height, binning) -> uint8 RGB")
        if scale is None:
            raise ValueError("a view callback needs its scale (sensor pixels per picture pixel)")
        return view, scale
    img = np.asarray(hires)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"hires must be uint8 [s*H, s*W, 3] RGB, got {img.dtype} {list(img.shape)}")
    if scale is None:
        if img.shape[0] % H or img.shape[1] * H != img.shape[0] * W:
            raise ValueError(
                f"hires is {img.shape[0]}x{img.shape[1]}, not a whole multiple of the {H}x{W} picture: give its scale"
            )
        scale = img.shape[0] // H
    if img.shape[:2] != (H * scale, W * scale):
        raise ValueError(
            f"hires must be the full sensor, {H * scale}x{W * scale} for the {H}x{W} picture at scale {scale}, "
            f"got {img.shape[0]}x{img.shape[1]}"
        )
    return SensorImage(img, scale), scale


def check_today(today: Any) -> str:
    """``today`` as an ISO date string, or a one-line ValueError."""
    if today is None:
        raise ValueError("coded stock needs today, the dispensing date (YYYY-MM-DD): FEFO and expiry are judged on it")
    try:
        return _dt.date.fromisoformat(str(today)).isoformat()
    except ValueError:
        raise ValueError(f"today must be an ISO date, YYYY-MM-DD, got {today!r}") from None


def _entry(item: Any, catalogue: Catalogue, k: int) -> DrugSpec:
    """One manifest SKU as the identity catalogue's entry (see the module docstring)."""
    if isinstance(item, str | int) and not isinstance(item, bool):
        item = {"gtin": str(item)} if str(item).isdigit() else {"name": str(item)}
    if not isinstance(item, dict):
        raise ValueError(f"manifest sku {k}: a name, a GTIN or an object with name, gtin, size_mm, got {item!r}")
    unknown = set(item) - {"name", "gtin", "size_mm"}
    if unknown:
        raise ValueError(f"manifest sku {k}: unknown fields {sorted(unknown)} (name, gtin, size_mm)")
    name, gtin = item.get("name"), item.get("gtin")
    if gtin is not None:
        gtin = str(gtin)
        problem = gtin_problem(gtin)
        if problem:
            raise ValueError(f"manifest sku {k}: {problem}")
    known = catalogue.by_gtin(gtin) if gtin is not None else None
    if known is None and name is not None and name in catalogue.names:
        known = catalogue.names.index(name)
        if gtin is not None:  # a known name with another GTIN is a contradiction, not a new SKU
            raise ValueError(
                f"manifest sku {k}: {name!r} has GTIN {catalogue[known].gtin} in the policy's catalogue, not {gtin}"
            )
    if known is not None:
        spec = catalogue[known]
        if name is not None and name != spec.name:
            raise ValueError(f"manifest sku {k}: GTIN {gtin} is {spec.name!r} in the policy's catalogue, not {name!r}")
        if "size_mm" in item and not np.allclose(np.asarray(item["size_mm"], float), spec.size_mm, atol=0.05):
            raise ValueError(f"manifest sku {k}: {spec.name} is {list(spec.size_mm)} mm in the policy's catalogue")
        return spec
    if gtin is None:
        raise ValueError(f"manifest sku {k}: {name!r} is not in the policy's catalogue: give its gtin and size_mm")
    if "size_mm" not in item:
        raise ValueError(f"manifest sku {k}: GTIN {gtin} is not in the policy's catalogue: give its size_mm")
    try:
        size = tuple(float(v) for v in item["size_mm"])
    except (TypeError, ValueError):
        raise ValueError(f"manifest sku {k}: size_mm must be 3 numbers (mm), got {item['size_mm']!r}") from None
    if len(size) != 3:
        raise ValueError(f"manifest sku {k}: size_mm must be 3 numbers (length, width, height mm), got {list(size)}")
    size = (*sorted(size[:2], reverse=True), size[2])
    grey = (0.5, 0.5, 0.5)
    spec = DrugSpec(str(name or f"gtin_{gtin.zfill(14)}"), size, 1.0, grey, grey, grey, gtin, (_PLACEHOLDER_LOT,))
    try:
        spec.validate()
    except ValueError as err:
        raise ValueError(f"manifest sku {k}: {err}") from None
    return spec


def tote_catalogue(manifest: Any, catalogue: Catalogue) -> tuple[Catalogue, str | None]:
    """(the identity catalogue of a tote's manifest, the manifest's ``today`` or None): its SKUs in its order, each
    the policy catalogue's entry where the GTIN or name is there (``catalogue``), else one of the given GTIN and
    size; a malformed manifest, an unknown name without a GTIN, a SKU twice: a one-line ValueError."""
    today = None
    if isinstance(manifest, dict):
        unknown = set(manifest) - {"skus", "today"}
        if unknown or "skus" not in manifest:
            raise ValueError(
                f"manifest must be {{'skus': [...], 'today': 'YYYY-MM-DD'}} or a list, got keys {sorted(manifest)}"
            )
        today, manifest = manifest.get("today"), manifest["skus"]
    if not isinstance(manifest, list) or not manifest:
        raise ValueError("manifest must list the tote's SKUs (names, GTINs or {name, gtin, size_mm}): none given")
    specs = [_entry(item, catalogue, k) for k, item in enumerate(manifest)]
    try:
        return Catalogue(tuple(specs)), None if today is None else check_today(today)
    except ValueError as err:
        raise ValueError(f"manifest: {' '.join(str(err).split())[:300]}") from None
