"""Configuration of SAC from pixels (registered with LeRobot as `pixel_sac`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.config_base import WindowPolicyConfig


@PreTrainedConfig.register_subclass("pixel_sac")
@dataclass
class PixelSACConfig(WindowPolicyConfig):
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
        self.check_fields(integers={"filters": 1, "feature_dim": 1, "hidden": 1, "augmentations": 1, "shift_pad": 0},
                          fractions=("discount", "critic_tau", "encoder_tau"),
                          positive=("init_temperature", "optimizer_lr", "temperature_lr"))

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
