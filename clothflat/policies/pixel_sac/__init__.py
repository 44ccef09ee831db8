"""SAC from pixels (`pixel_sac`: the CURL-SAC and DrQ-SAC baselines) as a LeRobot policy."""

from clothflat.policies.pixel_sac.configuration_pixel_sac import PixelSACConfig
from clothflat.policies.pixel_sac.modeling_pixel_sac import PixelSACPolicy

__all__ = ["PixelSACConfig", "PixelSACPolicy"]
