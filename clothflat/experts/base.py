"""The common base of the scripted experts: seed, env geometry, action noise and the no-op."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.geometry import corner_ids, noop_point, to_action

NOISE = 0.05  # the noisy experts' uniform error per action coordinate: 5% of pixel space


class Expert:
    """A seeded policy `policy(obs, info) -> float32 (4,)` with uniform action noise of `noise` per
    coordinate (pixel units, clipped to [-1, 1]); subclasses implement `__call__` and may extend `reset`.
    `stopped` says whether the last action was the policy's stop (`noop`: it leaves the cloth alone), which
    the data records as a stop and evaluation counts as one, not as a mis-pick."""

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0):
        self.rng = np.random.default_rng(seed)
        self.config = config or ClothConfig()
        self.noise = float(noise)
        self.flat = self.config.flat_positions()
        self.corner_ids = corner_ids(self.config.resolution)
        self.stopped = False

    def reset(self) -> None:
        """Start of an episode: nothing to clear by default."""

    def finish(self, action: np.ndarray, stop: bool = False) -> np.ndarray:
        """Add the noise, clip to [-1, 1], cast to float32; `stop` marks the action as the policy's stop."""
        self.stopped = bool(stop)
        action = np.asarray(action, dtype=np.float64)
        if self.noise > 0:
            action = action + self.rng.uniform(-self.noise, self.noise, 4)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def act(self, pick_xy: np.ndarray, place_xy: np.ndarray) -> np.ndarray:
        """The action picking at world point `pick_xy` and placing at `place_xy`."""
        return self.finish(to_action(pick_xy, place_xy, self.config))

    def noop(self, vertices: np.ndarray) -> np.ndarray:
        """The stop: a pick far from the cloth (the view border point farthest from it), so nothing moves. An
        expert returns it when its stop rule holds or when it finds nothing to move; either is absorbing (the
        state does not change, so neither does its choice), so both are its stop."""
        p = noop_point(vertices, self.config)
        return self.finish(np.r_[p, p], stop=True)
