"""VisuoSpatial Foresight (`vsf`: CDNA video prediction planned through by CEM) as a LeRobot policy."""

from clothflat.policies.vsf.configuration_vsf import VSFConfig
from clothflat.policies.vsf.modeling_vsf import VSFPolicy

__all__ = ["VSFConfig", "VSFPolicy"]
