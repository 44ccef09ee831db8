"""The environment for LeRobot's tooling: `lerobot-eval --env.type=clothflat
--env.discover_packages_path=clothflat.env.lerobot_env`.

LeRobot's evaluation feeds `pixels` images as uint8 (H, W, C); this wrapper gives it the RGB image and
the cloth mask (as 0/255 RGB), so the rgb-input variants of planet_clothpick run there with the
observed mask. Depth, a float image, does not pass that path: evaluate depth variants with
`clothflat eval`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from clothflat.env.config import DEFAULT_PHYSICS, PHYSICS, ClothConfig
from clothflat.env.gym_env import ClothFlattenEnv

PIXELS_ID = "clothflat/ClothFlattenPixels-v0"


class PixelsObservation(gym.ObservationWrapper):
    """{"pixels": {"rgb": uint8 (H, W, 3), "mask": uint8 (H, W, 3)}} observations."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        n = env.observation_space["rgb"].shape[0]
        image = gym.spaces.Box(0, 255, (n, n, 3), np.uint8)
        self.observation_space = gym.spaces.Dict({"pixels": gym.spaces.Dict({"rgb": image, "mask": image})})
        self._max_episode_steps = env.unwrapped.config.max_steps  # read by lerobot-eval

    def observation(self, observation: dict) -> dict:
        mask = np.repeat(observation["mask"][..., None].astype(np.uint8) * 255, 3, axis=2)
        return {"pixels": {"rgb": observation["rgb"], "mask": mask}}


def make_pixels_env(**kwargs) -> gym.Env:
    """ClothFlattenEnv with LeRobot-style pixel observations."""
    return PixelsObservation(ClothFlattenEnv(**kwargs))


if PIXELS_ID not in gym.registry:
    gym.register(id=PIXELS_ID, entry_point="clothflat.env.lerobot_env:make_pixels_env", max_episode_steps=None)


@EnvConfig.register_subclass("clothflat")
@dataclass
class ClothFlattenEnvConfig(EnvConfig):
    """LeRobot env config of the cloth-flattening task (20 pick-and-place steps)."""

    task: str | None = "ClothFlattenPixels-v0"
    fps: int = 2
    episode_length: int = 20
    image_size: int = 64
    physics: str = DEFAULT_PHYSICS  # a ClothConfig.for_physics name (`--env.physics=v1`)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {"action": "action", "rgb": "observation.images.rgb",
                                 "mask": "observation.images.mask"}
    )

    def __post_init__(self):
        task = PIXELS_ID.split("/", 1)[1]
        if self.task != task:
            raise ValueError(f"env.task={self.task!r}: the clothflat env's one task is {task!r}")
        for name, least in (("fps", 1), ("episode_length", 1), ("image_size", 8)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < least:
                raise ValueError(f"env.{name}={value!r}: an integer >= {least}")
        if self.physics not in PHYSICS:
            raise ValueError(f"env.physics={self.physics!r}: choose one of {', '.join(PHYSICS)}")
        shape = (self.image_size, self.image_size, 3)
        self.features = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
                         "rgb": PolicyFeature(type=FeatureType.VISUAL, shape=shape),
                         "mask": PolicyFeature(type=FeatureType.VISUAL, shape=shape)}

    @property
    def package_name(self) -> str:
        return "clothflat"

    @property
    def gym_kwargs(self) -> dict:
        return {"config": ClothConfig.for_physics(self.physics, max_steps=self.episode_length,
                                                  image_size=self.image_size)}
