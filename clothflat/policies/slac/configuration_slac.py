"""Configuration of the SLAC baseline (registered with LeRobot as `slac`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.config_base import WindowPolicyConfig


@PreTrainedConfig.register_subclass("slac")
@dataclass
class SLACConfig(WindowPolicyConfig):
    """SLAC (Lee et al., 2020) on 64x64 RGB: latents z1 (`z1` Gaussians) and z2 (`z2` Gaussians), with
    p(z1' | z2, a), p(z2' | z1', z2, a) (shared by the posterior), q(z1' | x', z2, a), an image decoder
    and a reward model r(z, a, z'), trained by the ELBO on windows of `sequence_length` frames; SAC
    (twin Q, tanh-Gaussian actor, `sac_hidden` units, moving-average targets by `critic_tau`, learned
    temperature) on the filtered latents, detached from the model. Episodes are truncated, so their
    targets bootstrap with `discount`; with `terminal_at_stop` a stop (`next.stop`) ends its episode, its
    target its reward alone (the fair protocol, docs/baselines.md). `controller` "actor" acts with the
    actor's mode (its pick moved onto the observed cloth mask with `mask_pick`); "cem" plans one step with
    ClothMaskPick-MPC (`population` x `iterations`, picks on the observed mask) on the reward model of the
    prior's next latent.
    """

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
    terminal_at_stop: bool = False
    mask_pick: bool = False
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def acting_fields(self) -> tuple[str, ...]:
        """The controller, its CEM's size and the actor's mask projection."""
        return ("controller", "population", "iterations", "elite_fraction", "mask_pick")

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value."""
        if self.controller not in ("actor", "cem"):
            raise ValueError(f"slac controller={self.controller!r}; choose one of ('actor', 'cem')")
        for name in ("terminal_at_stop", "mask_pick"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"slac {name}={getattr(self, name)!r} must be true or false")
        self.check_fields(integers={"z1": 1, "z2": 1, "hidden": 1, "cnn_depth": 1, "embedding": 1, "sac_hidden": 1,
                                    "sequence_length": 2, "population": 2, "iterations": 1},
                          fractions=("discount", "critic_tau", "elite_fraction"),
                          positive=("init_temperature", "optimizer_lr", "sac_lr", "temperature_lr", "kl_scale",
                                    "reward_scale"))

    # what clothflat's training loop reads
    @property
    def input_keys(self) -> tuple[str, ...]:
        return ("rgb",)

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ("rgb",)

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)
