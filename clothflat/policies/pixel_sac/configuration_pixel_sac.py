"""Configuration of SAC from pixels (registered with LeRobot as `pixel_sac`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.planet_clothpick.configuration_planet_clothpick import IMAGE_KEY


@PreTrainedConfig.register_subclass("pixel_sac")
@dataclass
class PixelSACConfig(PreTrainedConfig):
    """Soft actor-critic on 64x64 RGB, trained offline on one-step transitions of the dataset.

    `variant` "drq" (Kostrikov et al.: random-shift augmentation of both observations, the target averaged
    over `augmentations` shifts) or "curl" (Laskin et al.: random shifts plus a contrastive loss between
    the online encoder's query and the moving-average encoder's key, weighted by `curl_scale`).
    Encoder: 4 conv layers of `filters` channels (the first at stride 2) -> `feature_dim` with LayerNorm
    and tanh; the critic's encoder learns from the critic (and CURL) loss, the actor reads its features
    detached. Twin Q networks and the actor are MLPs of `hidden` units; target networks follow by
    `critic_tau` (encoder `encoder_tau`); the temperature is learned towards entropy -4 from
    `init_temperature`. Rewards are the dataset's (the paper's reward); episodes are truncated, not
    terminated, so every target bootstraps with `discount`.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {"VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.IDENTITY,
                                 "ENV": NormalizationMode.IDENTITY, "ACTION": NormalizationMode.IDENTITY}
    )
    variant: str = "drq"
    filters: int = 32
    feature_dim: int = 50
    hidden: int = 1024
    discount: float = 0.99
    critic_tau: float = 0.01
    encoder_tau: float = 0.05
    init_temperature: float = 0.1
    augmentations: int = 2
    shift_pad: int = 4
    curl_scale: float = 1.0
    optimizer_lr: float = 1e-3
    temperature_lr: float = 1e-4
    grad_clip_norm: float = 100.0
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value."""
        if self.variant not in ("drq", "curl"):
            raise ValueError(f"pixel_sac variant={self.variant!r}; choose one of ('drq', 'curl')")
        for name in ("filters", "feature_dim", "hidden", "augmentations"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"pixel_sac {name}={value!r} must be an integer >= 1")
        if not isinstance(self.shift_pad, int) or self.shift_pad < 0:
            raise ValueError(f"pixel_sac shift_pad={self.shift_pad!r} must be an integer >= 0")
        for name in ("discount", "critic_tau", "encoder_tau"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(f"pixel_sac {name}={value!r} must be in [0, 1]")
        for name in ("init_temperature", "optimizer_lr", "temperature_lr"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"pixel_sac {name}={value!r} must be a finite number > 0")

    # what clothflat's training loop reads
    @property
    def input_keys(self) -> tuple[str, ...]:
        return ("rgb",)

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ()

    @property
    def sequence_length(self) -> int:
        return 2  # a transition: observation, action, reward, next observation

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if self.input_features and IMAGE_KEY.format("rgb") not in self.input_features:
            raise ValueError(f"pixel_sac needs the dataset feature {IMAGE_KEY.format('rgb')}")

    @property
    def observation_delta_indices(self) -> list:
        return [0, 1]

    @property
    def action_delta_indices(self) -> list:
        return [0, 1]

    @property
    def reward_delta_indices(self) -> list:
        return [0, 1]
