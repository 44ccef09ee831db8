"""clothflat: cloth flattening with MuJoCo, LeRobot datasets and latent-dynamics planning."""

import gymnasium as _gym

__version__ = "1.0.0"

if "clothflat/ClothFlatten-v0" not in _gym.registry:
    _gym.register(id="clothflat/ClothFlatten-v0", entry_point="clothflat.env.gym_env:ClothFlattenEnv",
                  max_episode_steps=None)
