"""Corner-biased random policy: pick at a corner of the mask found by the Harris detector."""

from __future__ import annotations

import cv2
import numpy as np

from clothflat.experts.mask_random import MaskRandomPolicy


def harris_corners(mask: np.ndarray, threshold: float = 0.1, block: int = 2, ksize: int = 3,
                   k: float = 0.04) -> np.ndarray:
    """(row, col) pixels of the mask's corners: local maxima of the Harris response above `threshold`
    times its maximum, each moved to the nearest mask pixel. (K, 2) int, K may be 0."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return np.zeros((0, 2), dtype=int)
    response = cv2.cornerHarris(mask.astype(np.float32), block, ksize, k)
    peak = response.max()
    if peak <= 0:
        return np.zeros((0, 2), dtype=int)
    local_max = response >= cv2.dilate(response, np.ones((3, 3), np.uint8))
    corners = np.argwhere(local_max & (response > threshold * peak))
    on = np.argwhere(mask)
    nearest = np.argmin(((corners[:, None, :] - on[None, :, :]) ** 2).sum(axis=2), axis=1)
    return np.unique(on[nearest], axis=0)


class CornerPolicy(MaskRandomPolicy):
    """Pick at a uniform point inside a randomly chosen Harris corner pixel of the mask (the jitter);
    place uniformly in [-1, 1]^2. Without corners it acts as mask-random."""

    def __init__(self, seed: int = 0, config=None, noise: float = 0.0, threshold: float = 0.1):
        super().__init__(seed, config, noise)
        self.threshold = threshold

    def pick(self, obs: dict) -> np.ndarray:
        mask = np.asarray(obs["mask"])
        corners = harris_corners(mask, self.threshold)
        if len(corners) == 0:
            return super().pick(obs)
        row, col = corners[self.rng.integers(len(corners))]
        u = self.rng.uniform(0.001, 0.999, 2)
        size = mask.shape[0]
        return np.array([(col + u[0]) * 2 / size - 1, (row + u[1]) * 2 / size - 1])
