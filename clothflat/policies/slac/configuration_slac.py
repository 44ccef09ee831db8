"""Configuration of the SLAC baseline (registered with LeRobot as `slac`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.planet_clothpick.configuration_planet_clothpick import IMAGE_KEY


@PreTrainedConfig.register_subclass("slac")
@dataclass
class SLACConfig(PreTrainedConfig):
    """SLAC (Lee et al., 2020) on 64x64 RGB: latents z1 (`z1` Gaussians) and z2 (`z2` Gaussians), with
    p(z1' | z2, a), p(z2' | z1', z2, a) (shared by the posterior), q(z1' | x', z2, a), an image decoder
    and a reward model r(z, a, z'), trained by the ELBO on windows of `sequence_length` frames; SAC
    (twin Q, tanh-Gaussian actor, `sac_hidden` units, moving-average targets by `critic_tau`, learned
    temperature) on the filtered latents, detached from the model. Episodes are truncated, so every
    target bootstraps with `discount`. `controller` "actor" acts with the actor's mode; "cem" plans one
    step with ClothMaskPick-MPC (`population` x `iterations`, picks on the observed mask) on the reward
    model of the prior's next latent.
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {"VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.IDENTITY,
                                 "ENV": NormalizationMode.IDENTITY, "ACTION": NormalizationMode.IDENTITY}
    )
    z1: int = 32
    z2: int = 256
    hidden: int = 256
    cnn_depth: int = 32
    embedding: int = 256
    sequence_length: int = 8
    kl_scale: float = 1.0
    reward_scale: float = 1.0
    sac_hidden: int = 256
    discount: float = 0.99
    critic_tau: float = 0.005
    init_temperature: float = 0.1
    optimizer_lr: float = 1e-4
    sac_lr: float = 3e-4
    temperature_lr: float = 3e-4
    grad_clip_norm: float = 100.0
    controller: str = "actor"
    population: int = 2000
    iterations: int = 30
    elite_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value."""
        if self.controller not in ("actor", "cem"):
            raise ValueError(f"slac controller={self.controller!r}; choose one of ('actor', 'cem')")
        minimum = {"z1": 1, "z2": 1, "hidden": 1, "cnn_depth": 1, "embedding": 1, "sac_hidden": 1,
                   "sequence_length": 2, "population": 2, "iterations": 1}
        for name, low in minimum.items():
            value = getattr(self, name)
            if not isinstance(value, int) or value < low:
                raise ValueError(f"slac {name}={value!r} must be an integer >= {low}")
        for name in ("discount", "critic_tau"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(f"slac {name}={value!r} must be in [0, 1]")
        for name in ("init_temperature", "optimizer_lr", "sac_lr", "temperature_lr", "kl_scale", "reward_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"slac {name}={value!r} must be a finite number > 0")
        if not 0 < self.elite_fraction <= 1:
            raise ValueError(f"slac elite_fraction={self.elite_fraction!r} must be in (0, 1]")

    # what clothflat's training loop reads
    @property
    def input_keys(self) -> tuple[str, ...]:
        return ("rgb",)

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ("rgb",)

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if self.input_features and IMAGE_KEY.format("rgb") not in self.input_features:
            raise ValueError(f"slac needs the dataset feature {IMAGE_KEY.format('rgb')}")

    @property
    def observation_delta_indices(self) -> list:
        return list(range(self.sequence_length))

    @property
    def action_delta_indices(self) -> list:
        return list(range(self.sequence_length))

    @property
    def reward_delta_indices(self) -> list:
        return list(range(self.sequence_length))
