"""Visible Connectivity Dynamics (`vcd`: point-cloud graph dynamics planned by random shooting) as a LeRobot
policy."""

from clothflat.policies.vcd.configuration_vcd import VCDConfig
from clothflat.policies.vcd.modeling_vcd import VCDPolicy

__all__ = ["VCDConfig", "VCDPolicy"]
