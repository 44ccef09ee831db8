"""Registers the `clothflat` env config and the pixel-observation gym id with LeRobot."""

import clothflat.env.lerobot_env  # noqa: F401
