"""Rewards chosen by name: the paper's shaped reward, plain NC, and Hoque et al.'s coverage improvement."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

PENALTY = -0.5
BONUS = 0.5
LARGE_ACTION = 0.7
FLAT_NC = 0.98


def paper_reward(nc, next_nc, action, mispick=False):
    """PlaNet-ClothPick's reward (reference section 2): ΔNC, then penalties and bonus, later rules winning.

    Works elementwise on floats, numpy arrays or torch tensors (actions (..., 4)), so the planner can
    score a batch with the same rule. `mispick` is unused: the paper detects a mis-pick from the
    coverage change alone.
    """
    xp, absmax = _array_namespace(next_nc, action)
    delta = next_nc - nc
    reward = xp.where((abs(delta) < 1e-4) & (next_nc < 1.0), PENALTY, delta)
    reward = xp.where(absmax > LARGE_ACTION, PENALTY, reward)
    reward = xp.where((nc > FLAT_NC) & (next_nc < FLAT_NC), PENALTY, reward)
    return xp.where(next_nc > FLAT_NC, BONUS, reward)


def _array_namespace(value, action):
    """numpy or torch, and max |action| over the last axis, for either kind of input."""
    if type(value).__module__.startswith("torch"):
        import torch  # only for tensor input: the env itself needs no torch

        return torch, action.abs().amax(-1)
    return np, np.max(np.abs(action), axis=-1)


def nc_reward(nc: float, next_nc: float, action: np.ndarray, mispick: bool = False) -> float:
    """The normalised coverage after the action."""
    return float(next_nc)


def coverage_improvement_reward(nc: float, next_nc: float, action: np.ndarray, mispick: bool = False) -> float:
    """Hoque et al. (2022): the change in coverage relative to the previous step."""
    return float(next_nc - nc)


REWARDS: dict[str, Callable[..., float]] = {
    "paper": paper_reward,
    "nc": nc_reward,
    "coverage_delta": coverage_improvement_reward,
}


def get_reward(name: str) -> Callable[..., float]:
    """Look a reward function up by name."""
    try:
        return REWARDS[name]
    except KeyError:
        raise ValueError(f"unknown reward {name!r}; choose one of {sorted(REWARDS)}") from None
