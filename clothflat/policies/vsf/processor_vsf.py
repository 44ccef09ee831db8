"""Pre- and post-processors of the VSF policy: planet_clothpick's (images are scaled inside the model)."""

from __future__ import annotations

from clothflat.policies.planet_clothpick.processor_planet_clothpick import (
    make_planet_clothpick_pre_post_processors as make_vsf_pre_post_processors,
)

__all__ = ["make_vsf_pre_post_processors"]
