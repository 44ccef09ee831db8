"""What clothflat's policy configs share: identity normalisation (images are scaled inside the models),
windows of `sequence_length` frames of observations, actions and rewards, no scheduler, the dataset
features they need, and field checks that name the bad value."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig

from clothflat.env.coverage import mask_nc

IMAGE_KEY = "observation.images.{}"


@dataclass
class WindowPolicyConfig(PreTrainedConfig):
    """A base for configs whose policies train on windows of frames; subclasses give `sequence_length`,
    `input_keys` and `output_keys`, and register themselves with `PreTrainedConfig.register_subclass`."""

    n_obs_steps: int = 1
    # The task of the data it was trained on (a ClothConfig.for_physics name: physics and camera framing),
    # set by `clothflat train`; None: a checkpoint from before clothflat 1.0, trained at the close framing.
    trained_task: str | None = None
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {"VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.IDENTITY,
                                 "ENV": NormalizationMode.IDENTITY, "ACTION": NormalizationMode.IDENTITY}
    )

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        if not self.input_features:
            return
        missing = [IMAGE_KEY.format(k) for k in dict.fromkeys(self.input_keys + self.output_keys)
                   if IMAGE_KEY.format(k) not in self.input_features]
        if missing:
            raise ValueError(f"{self.type} needs dataset features {missing}")

    @property
    def observation_delta_indices(self) -> list:
        return list(range(self.sequence_length))

    @property
    def action_delta_indices(self) -> list:
        return list(range(self.sequence_length))

    @property
    def reward_delta_indices(self) -> list:
        return list(range(self.sequence_length))

    def acting_fields(self) -> tuple[str, ...]:
        """The fields that say how a trained model acts, not what it learned: those `clothflat eval --planner`
        may change (none here)."""
        return ()

    def check_fields(self, integers: dict[str, int] = (), fractions: tuple[str, ...] = (),
                     positive: tuple[str, ...] = (), ranges: dict[str, tuple[float, float]] = ()) -> None:
        """Refuse, by name and value: `integers` below their minimum, `fractions` outside [0, 1], `positive`
        fields that are not finite numbers > 0, and `ranges` fields that are not finite numbers in [low, high]
        (`high` may be math.inf). Booleans are not numbers here."""
        for name, low in dict(integers).items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{self.type} {name}={value!r} must be an integer >= {low}")
        for name, (low, high) in {**{name: (0, 1) for name in fractions}, **dict(ranges)}.items():
            value = getattr(self, name)
            if not (_is_finite_number(value) and low <= value <= high):
                bound = f">= {low}" if high == math.inf else f"in [{low}, {high}]"
                raise ValueError(f"{self.type} {name}={value!r} must be a finite number {bound}")
        for name in positive:
            value = getattr(self, name)
            if not (_is_finite_number(value) and value > 0):
                raise ValueError(f"{self.type} {name}={value!r} must be a finite number > 0")


@dataclass
class MaskStopConfig(WindowPolicyConfig):
    """A window config with the stop rule read off the observed cloth mask: the policy stops (a no-op off the
    cloth) once the mask's pixels over `stop_mask_scale` (its pixels per unit of NC near flat: 433 at task
    v3) read an NC of at least `stop_nc`; None never stops."""

    stop_nc: float | None = 0.99
    stop_mask_scale: float = 433.0

    def check_stop_rule(self) -> None:
        """Refuse a bad `stop_nc` or `stop_mask_scale` by name and value."""
        self.check_fields(positive=("stop_mask_scale",))
        if self.stop_nc is not None:
            self.check_fields(fractions=("stop_nc",))

    def mask_reads_flat(self, mask) -> bool:
        """Whether the observed mask (H, W) bool says the cloth is flat enough to stop."""
        return self.stop_nc is not None and mask_nc(mask, self.stop_mask_scale) >= self.stop_nc


def _is_finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
