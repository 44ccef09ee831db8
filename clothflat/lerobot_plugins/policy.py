"""Registers the `planet_clothpick` policy config with LeRobot."""

import clothflat.policies  # noqa: F401
