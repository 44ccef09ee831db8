"""SLAC as a LeRobot policy (`slac`): a two-level stochastic latent model with SAC on its latents."""

from clothflat.policies.slac.configuration_slac import SLACConfig
from clothflat.policies.slac.modeling_slac import SLACPolicy

__all__ = ["SLACConfig", "SLACPolicy"]
