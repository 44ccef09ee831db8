"""LeRobot plugin entry point: `--env.discover_packages_path=clothflat.lerobot_plugins` (or the
`--policy.` form) imports the submodules below, which register clothflat's env and policy configs."""
