"""What clothflat's policy configs share: identity normalisation (images are scaled inside the models),
windows of `sequence_length` frames of observations, actions and rewards, no scheduler, the dataset
features they need, and field checks that name the bad value."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig

IMAGE_KEY = "observation.images.{}"


@dataclass
class WindowPolicyConfig(PreTrainedConfig):
    """A base for configs whose policies train on windows of frames; subclasses give `sequence_length`,
    `input_keys` and `output_keys`, and register themselves with `PreTrainedConfig.register_subclass`."""

    n_obs_steps: int = 1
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

    def check_fields(self, integers: dict[str, int] = (), fractions: tuple[str, ...] = (),
                     positive: tuple[str, ...] = ()) -> None:
        """Refuse, by name and value: `integers` below their minimum, `fractions` outside [0, 1], and
        `positive` fields that are not finite numbers > 0."""
        for name, low in dict(integers).items():
            value = getattr(self, name)
            if not isinstance(value, int) or value < low:
                raise ValueError(f"{self.type} {name}={value!r} must be an integer >= {low}")
        for name in fractions:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value <= 1):
                raise ValueError(f"{self.type} {name}={value!r} must be in [0, 1]")
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{self.type} {name}={value!r} must be a finite number > 0")
