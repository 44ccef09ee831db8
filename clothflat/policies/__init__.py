"""LeRobot policies of clothflat (import registers them with LeRobot's config registry)."""

from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy

__all__ = ["PlaNetClothPickConfig", "PlaNetClothPickPolicy"]
