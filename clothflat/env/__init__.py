"""The MuJoCo cloth pick-and-place environment."""

from clothflat.env.config import ClothConfig
from clothflat.env.crumple import CrumpleConfig
from clothflat.env.gym_env import ClothFlattenEnv, validate_action
from clothflat.env.states import StateBank, build_bank, load_states

ENV_ID = "clothflat/ClothFlatten-v0"

__all__ = ["ENV_ID", "ClothConfig", "ClothFlattenEnv", "CrumpleConfig", "StateBank", "build_bank", "load_states",
           "validate_action"]
