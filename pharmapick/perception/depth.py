"""Table-plane estimation from a depth image and heights above the table.

The table is the dominant plane furthest from the camera. For a pinhole camera the inverse z-depth of a plane
is affine in the pixel coordinates, ``1/z = a u + b v + c``, so we fit that model robustly on a subsampled
grid: start from the 90th percentile of the valid depths (table pixels are the deepest ones as long as the
table covers more than 10% of the image), then refit on the inliers with shrinking tolerances.
This is exact for a tilted camera as well as for the top-down one.
When the extrinsics and the table height are known,
:func:`pharmapick.perception.camera.table_depth_map` gives the same map from geometry alone.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_depth_2d", "estimate_table_depth", "height_above_table", "valid_depth"]

_TOLERANCES_M = (0.02, 0.008, 0.004)


def as_depth_2d(depth: np.ndarray) -> np.ndarray:
    """Return a float32 [H, W] view of a depth image given as [H, W] or [H, W, 1]."""
    d = np.asarray(depth)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise ValueError(f"depth must be [H, W] or [H, W, 1], got shape {tuple(np.shape(depth))}")
    return d.astype(np.float32, copy=False)


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Boolean mask of usable depth pixels: finite and strictly positive."""
    d = as_depth_2d(depth)
    return np.isfinite(d) & (d > 0)


def estimate_table_depth(depth: np.ndarray, *, stride: int = 8) -> np.ndarray | None:
    """Fit the table plane to a depth image: its z-depth map [H, W] float32, or None without valid depth."""
    d = as_depth_2d(depth)
    H, W = d.shape
    sub = d[::stride, ::stride]
    vv, uu = np.mgrid[0:H:stride, 0:W:stride]
    ok = np.isfinite(sub) & (sub > 0)
    if ok.sum() < 3:
        return None
    z, u, v = sub[ok].astype(np.float64), uu[ok].astype(np.float64), vv[ok].astype(np.float64)
    coef = np.array([0.0, 0.0, 1.0 / np.percentile(z, 90)])
    A = np.stack([u, v, np.ones_like(u)], axis=1)
    for tol in _TOLERANCES_M:
        plane = 1.0 / (A @ coef)
        inl = np.abs(z - plane) < tol
        if inl.sum() < 3:
            break
        coef, *_ = np.linalg.lstsq(A[inl], 1.0 / z[inl], rcond=None)
    if abs(coef[0]) * W + abs(coef[1]) * H < 1e-9 * abs(coef[2]):  # fronto-parallel table: a constant map
        return np.full((H, W), 1.0 / coef[2], np.float32)
    inv = np.add.outer(
        (coef[1] * np.arange(H)).astype(np.float32), (coef[0] * np.arange(W) + coef[2]).astype(np.float32)
    )
    with np.errstate(divide="ignore"):
        table = np.reciprocal(inv, out=inv)
    table[~(table > 0)] = np.nan
    return table


def height_above_table(depth: np.ndarray, table_depth: np.ndarray | float) -> np.ndarray:
    """Height above the table along the optical axis [H, W] float32 (metres); invalid pixels give 0."""
    d = as_depth_2d(depth)
    h = np.asarray(table_depth, dtype=np.float32) - d
    h[~np.isfinite(h) | ~(d > 0)] = 0.0
    return h
