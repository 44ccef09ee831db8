"""A simple corner-pulling policy on the true corner positions (the demo's baseline, not the oracle)."""

from __future__ import annotations

import numpy as np


class CornerPullPolicy:
    """Pick the visible corner that lies closest to the cloth's centre and pull it outwards.

    The place point lies on the line from the mask's centroid through the corner, at `reach` (pixel
    units) from the centroid: about the half-diagonal of the flat cloth at task v3's framing (0.43).
    """

    stopped = False  # it never stops

    def __init__(self, seed: int = 0, reach: float = 0.44, noise: float = 0.0):
        self.rng = np.random.default_rng(seed)
        self.reach = reach
        self.noise = noise

    def reset(self) -> None:
        """Nothing to clear between episodes."""

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        mask = np.asarray(obs["mask"])
        size = mask.shape[0]
        rows, cols = np.nonzero(mask)
        if len(rows) == 0:
            return np.zeros(4, dtype=np.float32)
        centre = np.array([(cols.mean() + 0.5) * 2 / size - 1, (rows.mean() + 0.5) * 2 / size - 1])
        corners = np.asarray(info["corners_pixel"], dtype=np.float64)
        visible = np.asarray(info["corners_visible"], dtype=bool)
        candidates = np.flatnonzero(visible) if visible.any() else np.arange(len(corners))
        dist = np.linalg.norm(corners[candidates] - centre, axis=1)
        k = candidates[np.argmin(dist)]
        direction = corners[k] - centre
        direction /= max(np.linalg.norm(direction), 1e-6)
        place = centre + self.reach * direction
        action = np.r_[corners[k], place] + self.noise * self.rng.normal(size=4)
        return np.clip(action, -1.0, 1.0).astype(np.float32)
