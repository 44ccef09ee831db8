"""Rewards chosen by name: the paper's shaped reward, plain NC, and Hoque et al.'s coverage improvement."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

PENALTY = -0.5
BONUS = 0.5
LARGE_ACTION = 0.7
FLAT_NC = 0.98


def paper_reward(nc: float, next_nc: float, action: np.ndarray, mispick: bool = False) -> float:
    """PlaNet-ClothPick's reward (reference section 2): ΔNC, then penalties and bonus, later rules winning.

    `mispick` is unused: the paper detects a mis-pick from the coverage change alone.
    """
    reward = next_nc - nc
    if abs(next_nc - nc) < 1e-4 and next_nc < 1.0:
        reward = PENALTY
    if np.max(np.abs(action)) > LARGE_ACTION:
        reward = PENALTY
    if nc > FLAT_NC and next_nc < FLAT_NC:
        reward = PENALTY
    if next_nc > FLAT_NC:
        reward = BONUS
    return float(reward)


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
