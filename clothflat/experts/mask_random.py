"""Random pick on the cloth mask, random place."""

from __future__ import annotations

import numpy as np

from clothflat.experts.base import Expert
from clothflat.experts.geometry import sample_in_mask


class MaskRandomPolicy(Expert):
    """Pick at a uniform point inside a uniformly chosen mask pixel; place uniformly in [-1, 1]^2.

    An empty mask gives a uniformly random pick.
    """

    def pick(self, obs: dict) -> np.ndarray:
        """A pick point on the mask (pixel space)."""
        point = sample_in_mask(np.asarray(obs["mask"]), self.rng)
        return self.rng.uniform(-1.0, 1.0, 2) if point is None else point

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        pick = self.pick(obs)
        return self.finish(np.r_[pick, self.rng.uniform(-1.0, 1.0, 2)])
