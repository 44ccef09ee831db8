"""Pre- and post-processors of the VCD policy: planet_clothpick's (images are read inside the model)."""

from __future__ import annotations

from clothflat.policies.planet_clothpick.processor_planet_clothpick import (
    make_planet_clothpick_pre_post_processors as make_vcd_pre_post_processors,
)

__all__ = ["make_vcd_pre_post_processors"]
