"""Scripted data policies behind one interface: `make_policy(name, seed)(obs, info) -> action`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from clothflat.experts.corner_pull import CornerPullPolicy
from clothflat.experts.oracle import OraclePolicy
from clothflat.experts.random_policy import RandomPolicy

Policy = Callable[[dict, dict], np.ndarray]

POLICIES: dict[str, type] = {
    "random": RandomPolicy,
    "corner-pull": CornerPullPolicy,
    "oracle": OraclePolicy,
}


def make_policy(name: str, seed: int = 0, **params) -> Policy:
    """A seeded scripted policy by name."""
    try:
        cls = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; choose one of {sorted(POLICIES)}") from None
    return cls(seed=seed, **params)


__all__ = ["POLICIES", "Policy", "make_policy"]
