"""Configuration of SAC and IQL from pixels (registered with LeRobot as `pixel_sac`)."""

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
    `init_temperature`. `variant` "iql" (Kostrikov et al., 2021: offline RL that never queries an action
    outside the data) keeps the encoder, the twin critics and the actor and adds a value head: the critics
    regress r + `discount` V(s'), V the `expectile` of the target critics' Q of the data's actions, and the
    actor maximises the data actions' log-likelihood weighted by exp(`iql_beta` A), capped at
    `iql_max_weight` (no temperature). Rewards are the dataset's (the paper's reward). Episodes are
    truncated at their step limit, so those targets bootstrap; with `terminal_at_stop` a stop (`next.stop`,
    the policy leaving the cloth alone) ends its episode: its target is its reward alone (the fair
    protocol, docs/baselines.md), while without it every target bootstraps, as in the authors' code.
    Acting: the actor's mode, its pick moved to the nearest pixel of the observed cloth mask with
    `mask_pick` (the drag kept); with `critic_candidates` N > 0, the best by the twin critics' minimum Q of
    that action and N pick-and-places picked on the observed cloth with drags uniform in [-`critic_drag`,
    `critic_drag`] per axis (drawn from a stream of `seed`, restarted at each reset; `acting_fields`).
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
    terminal_at_stop: bool = False
    expectile: float = 0.7
    iql_beta: float = 3.0
    iql_max_weight: float = 100.0
    mask_pick: bool = False
    critic_candidates: int = 0
    critic_drag: float = 0.4
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value."""
        if self.variant not in ("drq", "curl", "iql"):
            raise ValueError(f"pixel_sac variant={self.variant!r}; choose one of ('drq', 'curl', 'iql')")
        for name in ("terminal_at_stop", "mask_pick"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"pixel_sac {name}={getattr(self, name)!r} must be true or false")
        self.check_fields(integers={"filters": 1, "feature_dim": 1, "hidden": 1, "augmentations": 1, "shift_pad": 0,
                                    "critic_candidates": 0, "seed": 0},
                          fractions=("discount", "critic_tau", "encoder_tau", "expectile"),
                          ranges={"critic_drag": (0.0, 2.0)},
                          positive=("init_temperature", "optimizer_lr", "temperature_lr", "iql_beta",
                                    "iql_max_weight"))

    def acting_fields(self) -> tuple[str, ...]:
        """The projection of the actor's pick onto the observed mask and the critic's choice among candidates."""
        return ("mask_pick", "critic_candidates", "critic_drag")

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
