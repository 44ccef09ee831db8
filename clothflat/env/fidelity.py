"""Measures of physical fidelity: layers that pass through each other, and how folds stack."""

from __future__ import annotations

import numpy as np

from clothflat.env.cloth import ClothSim

MIN_GRID_SEPARATION = 3  # vertex pairs at least this many grid steps apart (Chebyshev) are not neighbours


def close_pairs(vertices: np.ndarray, resolution: int, radius: float, factor: float = 1.5) -> int:
    """Vertex pairs that are not grid neighbours (Chebyshev grid distance >= 3) yet lie closer than
    `factor` vertex radii: with cloth-cloth contact two layers stay two radii apart, so such pairs mean
    the cloth passed through (or into) itself."""
    ix, iy = np.divmod(np.arange(len(vertices)), resolution)
    grid = np.maximum(np.abs(ix[:, None] - ix[None, :]), np.abs(iy[:, None] - iy[None, :]))
    dist = np.linalg.norm(vertices[:, None, :] - vertices[None, :, :], axis=-1)
    close = (grid >= MIN_GRID_SEPARATION) & (dist < factor * radius)
    return int(np.triu(close, 1).sum())


def fold(sim: ClothSim, kind: str) -> dict:
    """From the flat cloth, fold it once and report how the folded part rests on the part below.

    'half': the middle of one edge is placed on the middle of the opposite edge; 'diagonal': one corner
    on the opposite corner. Returns the folded part's mean vertex height (m), its mean height over the
    part it was folded onto, the close pairs and whether the picker grasped anything.
    """
    c = sim.config
    n, half = c.resolution, c.size / 2
    sim.set_state(sim.flat_state)
    ix, iy = np.divmod(np.arange(n * n), n)
    flat = c.flat_positions()
    if kind == "half":
        pick, place = np.array([-half, flat[n // 2, 1]]), np.array([half, flat[n // 2, 1]])
        folded = ix < (n - 1) / 2
        below = ix > (n - 1) / 2
    elif kind == "diagonal":
        pick, place = np.array([-half, -half]), np.array([half, half])
        folded = ix + iy < n - 1
        below = ix + iy > n - 1
    else:
        raise ValueError(f"fold kind {kind!r}: choose 'half' or 'diagonal'")
    result = sim.pick_and_place(pick, place)
    v = sim.vertices()
    return {
        "height": float(v[folded, 2].mean()),
        "over_below": float(v[folded, 2].mean() - v[below, 2].mean()),
        "close_pairs": close_pairs(v, n, c.vertex_radius),
        "grasped": not result.mispick,
    }


def layer_drag(sim: ClothSim, distance: float = 0.05) -> dict:
    """How the layers of a half fold slide on each other: the top layer's middle vertex is dragged
    `distance` along the crease. Returns the mean displacement along the drag, over `distance`, of the top
    layer ('top': near 1 when it slides over the lower one as a sheet, lower when friction holds it back)
    and of the lower layer ('lower': how much the top layer's friction carries it along)."""
    c = sim.config
    n = c.resolution
    fold(sim, "half")
    ix = np.arange(n * n) // n
    folded, below = ix < (n - 1) / 2, ix > (n - 1) / 2
    v = sim.vertices()
    middle = np.array([c.size / 4, 0.0])
    candidates = np.flatnonzero(folded)
    top = candidates[np.argmin(np.linalg.norm(v[candidates, :2] - middle, axis=1))]
    start = v[:, 1].copy()
    sim.grasp(int(top))
    lift = v[top, 2] + 0.005
    sim.move_to([v[top, 0], v[top, 1], lift], c.move_speed)
    sim.move_to([v[top, 0], v[top, 1] + distance, lift], 0.1)
    sim.release()
    sim.settle(c.settle_time)
    moved = (sim.vertices()[:, 1] - start) / distance
    return {"top": float(moved[folded].mean()), "lower": float(moved[below].mean())}
