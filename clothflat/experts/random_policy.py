"""Uniformly random pick-and-place in pixel space."""

from __future__ import annotations

import numpy as np


class RandomPolicy:
    """Pick and place uniformly in [-1, 1]^2 each."""

    stopped = False  # it never stops

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Nothing to clear between episodes."""

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, 4).astype(np.float32)
