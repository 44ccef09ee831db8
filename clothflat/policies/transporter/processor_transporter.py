"""Pre- and post-processors of the Transporter policy: planet_clothpick's (images are scaled inside the model)."""

from __future__ import annotations

from clothflat.policies.planet_clothpick.processor_planet_clothpick import (
    make_planet_clothpick_pre_post_processors as make_transporter_pre_post_processors,
)

__all__ = ["make_transporter_pre_post_processors"]
