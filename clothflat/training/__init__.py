"""Training of the world-model policy on clothflat datasets (LeRobot checkpoint layout and flags)."""
