"""Dreamer as a LeRobot policy (`dreamer`): the PlaNet-ClothPick world model with an actor and a value."""

from clothflat.policies.dreamer.configuration_dreamer import DreamerConfig
from clothflat.policies.dreamer.modeling_dreamer import DreamerPolicy

__all__ = ["DreamerConfig", "DreamerPolicy"]
