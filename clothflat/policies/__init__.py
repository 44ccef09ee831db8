"""LeRobot policies of clothflat (import registers them with LeRobot's config registry)."""

from clothflat.policies.dreamer import DreamerConfig, DreamerPolicy
from clothflat.policies.pixel_sac import PixelSACConfig, PixelSACPolicy
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.slac import SLACConfig, SLACPolicy
from clothflat.policies.transporter import TransporterConfig, TransporterPolicy
from clothflat.policies.vcd import VCDConfig, VCDPolicy
from clothflat.policies.vsf import VSFConfig, VSFPolicy

__all__ = ["DreamerConfig", "DreamerPolicy", "PixelSACConfig", "PixelSACPolicy", "PlaNetClothPickConfig",
           "PlaNetClothPickPolicy", "SLACConfig", "SLACPolicy", "TransporterConfig", "TransporterPolicy",
           "VCDConfig", "VCDPolicy", "VSFConfig", "VSFPolicy"]
