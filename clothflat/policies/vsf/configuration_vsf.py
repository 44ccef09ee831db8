"""Configuration of the VisuoSpatial Foresight baseline (registered with LeRobot as `vsf`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.config_base import MaskStopConfig
from clothflat.policies.planet_clothpick.world_model import expand_keys


@PreTrainedConfig.register_subclass("vsf")
@dataclass
class VSFConfig(MaskStopConfig):
    """VisuoSpatial Foresight (Hoque et al., 2020): an action-conditioned video-prediction model in pixel
    space, planned through by the cross-entropy method with a coverage cost.

    The predictor is a deterministic CDNA model in the manner of SV2P (Finn et al., 2016; Babaeizadeh et
    al., 2018) over the `inputs` images (by default RGB-D, as VSF, and the cloth mask, whose predicted
    pixels are the cost): a stride-2 convolutional encoder to an 8x8 map, the action's embedding added at
    every cell, one ConvLSTM there, and a decoder with skip connections to 32x32, upsampled to per-pixel
    heads; the next frame composites, by per-pixel softmax
    masks, the current frame, `kernels` copies of it moved by predicted `kernel_size` kernels (CDNA) and
    a generated frame (for the moves larger than a kernel). With `action_maps` the encoder also reads two
    Gaussian channels at the pick and the place (ours: a pick-and-place moves cloth across the image in one
    step). Training: the L2 error of `sequence_length - 1` predicted frames, each from the model's own
    previous prediction (the first from the data), `mask_weight` on the mask channel.

    Acting (`acting_fields`): CEM over `horizon` pick-and-places (`population`, `iterations`,
    `elite_fraction`; picks restricted to the observed cloth mask when `mask_pick`; the elites' mean or, with
    `planner_returns="best"`, the best sample seen) maximising the pixels the predicted mask after the last
    calls cloth (above 0.5); it stops (a no-op off the cloth, `policy.stopped`) when the observed mask reads an
    NC of at least `stop_nc` (pixels over `stop_mask_scale`), or, with `no_op_candidate`, when the model
    predicts that doing nothing covers more than the plan's first action (doing nothing is a candidate, as in
    VCD; VSF itself has no stop). The last plan's predicted NC gain over doing nothing (predicted cloth pixels
    over `stop_mask_scale`) is `policy.predicted_gain` (experiments/gain_margin.py).
    """

    inputs: str = "rgbd+mask"
    width: int = 16
    kernels: int = 10
    kernel_size: int = 5
    action_maps: bool = True
    action_sigma: float = 2.0
    sequence_length: int = 3
    mask_weight: float = 1.0
    optimizer_lr: float = 1e-3
    grad_clip_norm: float = 10.0
    # Acting
    population: int = 200
    iterations: int = 3
    elite_fraction: float = 0.1
    horizon: int = 1
    mask_pick: bool = True
    planner_returns: str = "mean"
    no_op_candidate: bool = True
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def acting_fields(self) -> tuple[str, ...]:
        """The planner's settings and the stop rule."""
        return ("population", "iterations", "elite_fraction", "horizon", "mask_pick", "planner_returns",
                "no_op_candidate", "stop_nc", "stop_mask_scale")

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value (also after acting overrides)."""
        try:
            keys = expand_keys(self.inputs)
        except (ValueError, AttributeError) as err:
            raise ValueError(f"vsf inputs={self.inputs!r}: {err}") from None
        if "mask" not in keys:
            raise ValueError(f"vsf inputs={self.inputs!r}: the coverage cost reads the predicted mask; add +mask")
        for name in ("action_maps", "mask_pick", "no_op_candidate"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"vsf {name}={getattr(self, name)!r} must be true or false")
        self.check_fields(integers={"width": 1, "kernels": 1, "kernel_size": 1, "sequence_length": 2,
                                    "population": 2, "iterations": 1, "horizon": 1, "seed": 0},
                          positive=("action_sigma", "mask_weight", "optimizer_lr", "grad_clip_norm",
                                    "elite_fraction"))
        if self.planner_returns not in ("mean", "best"):
            raise ValueError(f"vsf planner_returns={self.planner_returns!r} must be 'mean' (the elites' mean) or "
                             "'best' (the best sample seen; with iterations=1, random shooting)")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"vsf kernel_size={self.kernel_size} must be odd (a kernel centred on its pixel)")
        if self.elite_fraction > 1:
            raise ValueError(f"vsf elite_fraction={self.elite_fraction} must be in (0, 1]")
        self.check_stop_rule()

    # what clothflat's training loop reads
    @property
    def image_keys(self) -> tuple[str, ...]:
        """The images the model reads and predicts, in channel order."""
        return expand_keys(self.inputs)

    @property
    def input_keys(self) -> tuple[str, ...]:
        return self.image_keys

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ()

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)
