"""A Transporter-style spatial imitation baseline (`transporter`: pick and place heatmaps) as a LeRobot policy."""

from clothflat.policies.transporter.configuration_transporter import TransporterConfig
from clothflat.policies.transporter.modeling_transporter import TransporterPolicy

__all__ = ["TransporterConfig", "TransporterPolicy"]
