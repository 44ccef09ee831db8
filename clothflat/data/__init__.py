"""Recipes, generation of LeRobot datasets (local or Ray), versions and mirrors, augmentation, loading."""
