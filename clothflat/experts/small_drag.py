"""Small drags of the cloth: pick on the mask, place nearby."""

from __future__ import annotations

import numpy as np

from clothflat.experts.mask_random import MaskRandomPolicy


class SmallDragPolicy(MaskRandomPolicy):
    """Pick uniformly inside the mask; place = pick + `scale` * N(0, 1) per coordinate, clipped."""

    def __init__(self, seed: int = 0, config=None, noise: float = 0.0, scale: float = 0.1):
        super().__init__(seed, config, noise)
        self.scale = scale

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        pick = self.pick(obs)
        return self.finish(np.r_[pick, pick + self.scale * self.rng.normal(size=2)])
