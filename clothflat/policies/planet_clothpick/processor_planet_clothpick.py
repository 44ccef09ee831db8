"""Pre- and post-processors of the PlaNet-ClothPick policy (LeRobot's default pipeline: images are
scaled inside the model, actions are already in [-1, 1])."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from clothflat.policies.planet_clothpick.configuration_planet_clothpick import PlaNetClothPickConfig


def make_planet_clothpick_pre_post_processors(
    config: PlaNetClothPickConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[PolicyProcessorPipeline[dict[str, Any], dict[str, Any]], PolicyProcessorPipeline[PolicyAction, PolicyAction]]:
    """Identity normalisation, batching and device placement."""
    return make_default_pre_post_processors(config, dataset_stats)
