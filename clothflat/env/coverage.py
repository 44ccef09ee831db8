"""Coverage, normalised coverage (NC), normalised improvement (NI), success and corner visibility."""

from __future__ import annotations

import numpy as np

COVERAGE_CELL = 0.0025  # side of a raster cell (m)
COVERAGE_EXTENT = 0.8  # the raster spans [-extent, extent]^2 in x and y (m)
SUCCESS_NC = 0.99


def rasterise(triangles_xy: np.ndarray, cell: float = COVERAGE_CELL, extent: float = COVERAGE_EXTENT) -> np.ndarray:
    """Boolean raster of the union of triangles (T, 3, 2) in world xy; a cell counts when its centre is inside."""
    n = int(round(2 * extent / cell))
    grid = np.zeros((n, n), dtype=bool)
    if len(triangles_xy) == 0:
        return grid
    tri = (np.asarray(triangles_xy, dtype=np.float64) + extent) / cell  # cell units
    lo = np.clip(np.floor(tri.min(axis=1)).astype(int), 0, n - 1)
    hi = np.clip(np.ceil(tri.max(axis=1)).astype(int), 0, n)
    span = int(max((hi - lo).max(), 1))
    offsets = np.arange(span)
    cx = lo[:, 0, None, None] + offsets[None, :, None]  # (T, span, 1)
    cy = lo[:, 1, None, None] + offsets[None, None, :]  # (T, 1, span)
    px, py = cx + 0.5, cy + 0.5
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]

    def edge(p, q):
        return (q[:, 0, None, None] - p[:, 0, None, None]) * (py - p[:, 1, None, None]) - (
            q[:, 1, None, None] - p[:, 1, None, None]
        ) * (px - p[:, 0, None, None])

    e0, e1, e2 = edge(a, b), edge(b, c), edge(c, a)
    inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
    inside &= (cx < hi[:, 0, None, None]) & (cy < hi[:, 1, None, None]) & (cx < n) & (cy < n)
    t, i, j = np.nonzero(inside)
    grid[cx[t, i, 0], cy[t, 0, j]] = True
    return grid


def coverage_area(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Area (m^2) of the cloth's xy projection: vertices (V, 3) and triangle vertex ids (T, 3)."""
    return float(rasterise(vertices[triangles][:, :, :2]).sum()) * COVERAGE_CELL**2


def normalised_coverage(coverage: float, flat_coverage: float) -> float:
    """NC = clip(coverage / flat coverage, 0, 1)."""
    return float(np.clip(coverage / flat_coverage, 0.0, 1.0))


def normalised_improvement(nc: float, initial_nc: float, flat_nc: float = 1.0) -> float:
    """NI = clip((NC - NC_0) / (max(NC_flat - NC_0, 0) + 1e-3), 0, 1)."""
    return float(np.clip((nc - initial_nc) / (max(flat_nc - initial_nc, 0.0) + 1e-3), 0.0, 1.0))


def corners_visible(
    vertices: np.ndarray,
    triangles: np.ndarray,
    corner_ids: np.ndarray,
    view_half_extent: float,
    tolerance: float = 0.001,
) -> np.ndarray:
    """Which corners a top-down camera sees: inside the view and not under cloth that is not their own.

    A corner is covered when a triangle that does not contain it lies over its xy position more than
    `tolerance` above it.
    """
    visible = np.zeros(len(corner_ids), dtype=bool)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    for n, cid in enumerate(corner_ids):
        p = vertices[cid]
        if np.abs(p[:2]).max() > view_half_extent:
            continue
        own = (triangles == cid).any(axis=1)
        w = _barycentric(p[:2], a[:, :2], b[:, :2], c[:, :2])
        over = (w >= 0).all(axis=1) & ~own
        height = (w * np.stack([a[:, 2], b[:, 2], c[:, 2]], axis=1)).sum(axis=1)
        visible[n] = not np.any(over & (height > p[2] + tolerance))
    return visible


def _barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric weights (T, 3) of the point p in each triangle; degenerate triangles give -1."""
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    wb = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    wc = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    w = np.stack([1 - wb - wc, wb, wc], axis=1)
    w[~ok] = -1.0
    return w


def is_success(nc: float, visible: np.ndarray) -> bool:
    """Success: every corner visible and NC >= 0.99."""
    return bool(np.all(visible) and nc >= SUCCESS_NC)


def mask_nc(mask, scale: float) -> float:
    """The NC read off a cloth mask (H, W) bool, array or tensor: its pixel count over `scale`, the mask
    pixels per unit of NC of nearly flat cloth (`mask_nc_scale`)."""
    return float(mask.sum()) / scale


def mask_nc_scale(mask_pixels: np.ndarray, nc: np.ndarray, min_nc: float = 0.9) -> float:
    """The cloth mask's pixels per unit of NC near flat: the median of pixels / NC over the states (arrays
    of equal length) whose NC is at least `min_nc`; a crumpled cloth's mask also counts its folds' outline,
    so the scale is fitted where a stop rule reads it."""
    mask_pixels, nc = np.asarray(mask_pixels, dtype=np.float64), np.asarray(nc, dtype=np.float64)
    if mask_pixels.shape != nc.shape:
        raise ValueError(f"mask_pixels {mask_pixels.shape} and nc {nc.shape} must have the same shape")
    near_flat = (nc >= min_nc) & (nc > 0)
    if not near_flat.any():
        raise ValueError(f"no state has NC >= min_nc={min_nc} (highest {nc.max(initial=0.0):.3f})")
    return float(np.median(mask_pixels[near_flat] / nc[near_flat]))
