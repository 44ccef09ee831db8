"""The mix policy: switches between simple and expert policies within an episode."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.base import NOISE, Expert
from clothflat.experts.corner import CornerPolicy
from clothflat.experts.mask_random import MaskRandomPolicy
from clothflat.experts.oracle import OraclePolicy
from clothflat.experts.random_policy import RandomPolicy
from clothflat.experts.small_drag import SmallDragPolicy

MIX_NAMES = ("random", "corner", "mask-random", "oracle", "noisy-oracle", "small-drag")


class MixPolicy(Expert):
    """Each step, with probability `switch_p` (and at the episode start) switch to a uniformly chosen
    one of `MIX_NAMES`; the chosen policy is reset when it takes over. `active_name` is the registered
    name of the acting policy (the data pipeline records it per step)."""

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0, switch_p: float = 0.3):
        super().__init__(seed, config, noise)
        self.switch_p = switch_p
        seeds = np.random.SeedSequence(seed).spawn(len(MIX_NAMES))
        s = [int(q.generate_state(1)[0]) for q in seeds]
        self.members = {
            "random": RandomPolicy(s[0]),
            "corner": CornerPolicy(s[1], self.config),
            "mask-random": MaskRandomPolicy(s[2], self.config),
            "oracle": OraclePolicy(s[3], self.config),
            "noisy-oracle": OraclePolicy(s[4], self.config, noise=NOISE),
            "small-drag": SmallDragPolicy(s[5], self.config),
        }
        self.reset()

    def reset(self) -> None:
        """Choose the first policy afresh."""
        self.active_name: str | None = None

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        if self.active_name is None or self.rng.random() < self.switch_p:
            self.active_name = MIX_NAMES[self.rng.integers(len(MIX_NAMES))]
            self.members[self.active_name].reset()
        member = self.members[self.active_name]
        return self.finish(member(obs, info), stop=member.stopped)
