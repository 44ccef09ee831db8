"""PlaNet-ClothPick as a LeRobot policy (`planet_clothpick`)."""

from clothflat.policies.planet_clothpick.configuration_planet_clothpick import PlaNetClothPickConfig
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import PlaNetClothPickPolicy

__all__ = ["PlaNetClothPickConfig", "PlaNetClothPickPolicy"]
