"""Configuration of the Transporter-style imitation baseline (registered with LeRobot as `transporter`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.config_base import MaskStopConfig
from clothflat.policies.planet_clothpick.world_model import expand_keys


@PreTrainedConfig.register_subclass("transporter")
@dataclass
class TransporterConfig(MaskStopConfig):
    """Behaviour cloning of pick-and-place demonstrations with two fully-convolutional heatmaps, after
    Transporter Networks (Zeng et al., 2020) and its cloth variants (Seita et al., 2021).

    The pick net reads the `inputs` images (`rgb`, `depth`, `mask`, `rgbd`, joined by '+') and two
    coordinate channels and gives one logit per pixel; the place net reads the same channels plus a
    Gaussian of `pick_sigma` pixels at the pick and gives the place logits. Each is a U-Net of `width`
    channels at full resolution, doubled (up to 4x) at each of `levels` stride-2 levels. Both train by
    cross-entropy against the demonstrated pick and place pixels (the place net sees the demonstrated
    pick), on single frames, skipping stops, mis-picks and terminal frames; `augment` gives every sample a
    random one of the 8 symmetries of the square view (images and actions alike).

    Acting (`acting_fields`): the pick is the best pixel on the observed cloth mask (any pixel with
    `mask_pick` False or an empty mask), the place the best pixel given it, both at pixel centres. With
    `stop_nc` set, the policy stops (a no-op off the cloth, `policy.stopped`) when the NC read off the
    observed mask (its pixels over `stop_mask_scale`, the mask pixels per unit of NC near flat: 433 at
    task v3) is at least `stop_nc`; None never stops.
    """

    inputs: str = "rgbd+mask"
    width: int = 16
    levels: int = 3
    pick_sigma: float = 2.0
    augment: bool = True
    optimizer_lr: float = 1e-4
    grad_clip_norm: float = 10.0
    mask_pick: bool = True

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def acting_fields(self) -> tuple[str, ...]:
        """The mask filter and the stop rule."""
        return ("mask_pick", "stop_nc", "stop_mask_scale")

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value (also after acting overrides)."""
        try:
            keys = expand_keys(self.inputs)
        except (ValueError, AttributeError) as err:
            raise ValueError(f"transporter inputs={self.inputs!r}: {err}") from None
        if not keys:
            raise ValueError(f"transporter inputs={self.inputs!r}: name at least one image")
        for name in ("augment", "mask_pick"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"transporter {name}={getattr(self, name)!r} must be true or false")
        self.check_fields(integers={"width": 1, "levels": 0}, positive=("pick_sigma", "optimizer_lr",
                                                                         "grad_clip_norm"))
        self.check_stop_rule()

    # what clothflat's training loop reads
    @property
    def image_keys(self) -> tuple[str, ...]:
        """The images the nets read."""
        return expand_keys(self.inputs)

    @property
    def input_keys(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys((*self.image_keys, "mask")))  # the mask filters the pick even when not read

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ()

    @property
    def sequence_length(self) -> int:
        return 1  # a frame and its action

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)
