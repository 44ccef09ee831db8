"""Scripted data policies behind one interface: `make_policy(name, seed)(obs, info) -> action`.

Every policy is seeded, returns a float32 (4,) pick-and-place action in pixel space [-1, 1] and has
`reset()`, called at the start of each episode. Names: random, corner-pull, mask-random, corner, oracle,
noisy-oracle, wrinkle, small-drag, mix, fold-<variant> and noisy-fold-<variant> for each of `FOLDS`.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from clothflat.experts.base import NOISE
from clothflat.experts.corner import CornerPolicy
from clothflat.experts.corner_pull import CornerPullPolicy
from clothflat.experts.fold import FOLDS, FoldPolicy
from clothflat.experts.mask_random import MaskRandomPolicy
from clothflat.experts.mix import MixPolicy
from clothflat.experts.oracle import OraclePolicy
from clothflat.experts.random_policy import RandomPolicy
from clothflat.experts.small_drag import SmallDragPolicy
from clothflat.experts.wrinkle import WrinklePolicy

Policy = Callable[[dict, dict], np.ndarray]

POLICIES: dict[str, Callable[..., Policy]] = {
    "random": RandomPolicy,
    "corner-pull": CornerPullPolicy,
    "mask-random": MaskRandomPolicy,
    "corner": CornerPolicy,
    "small-drag": SmallDragPolicy,
    "oracle": OraclePolicy,
    "noisy-oracle": partial(OraclePolicy, noise=NOISE),
    "wrinkle": WrinklePolicy,
    "mix": MixPolicy,
    **{f"fold-{v}": partial(FoldPolicy, variant=v) for v in FOLDS},
    **{f"noisy-fold-{v}": partial(FoldPolicy, variant=v, noise=NOISE) for v in FOLDS},
}


def make_policy(name: str, seed: int = 0, **params) -> Policy:
    """A seeded scripted policy by name; `params` go to its constructor (e.g. config=, noise=)."""
    try:
        factory = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; choose one of {sorted(POLICIES)}") from None
    return factory(seed=seed, **params)


__all__ = ["FOLDS", "NOISE", "POLICIES", "Policy", "make_policy"]
