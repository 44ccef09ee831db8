"""Configuration of the PlaNet-ClothPick world-model policy (registered with LeRobot as `planet_clothpick`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.planning import CEMConfig
from clothflat.policies.config_base import IMAGE_KEY, WindowPolicyConfig
from clothflat.policies.planet_clothpick.world_model import RANKING_LOSSES, expand_keys

__all__ = ["IMAGE_KEY", "PlaNetClothPickConfig", "acting_settings"]


@PreTrainedConfig.register_subclass("planet_clothpick")
@dataclass
class PlaNetClothPickConfig(WindowPolicyConfig):
    """PlaNet-ClothPick (Kadi & Terzić): an RSSM trained offline on pick-and-place episodes, acting with
    ClothMaskPick-MPC. Defaults are the authors' configuration (reference sections 3 and 4).

    I/O: `inputs` is rgb, depth or rgbd; `outputs` any of rgb, depth, mask, rgbd joined by '+'
    (e.g. RGB2Mask = inputs rgb, outputs mask).
    Model: `deter`, `stoch`, `hidden`, `embedding` sizes, `cnn_depth` (channels of the first conv),
    `min_std` of the Gaussians; `latent` "gaussian" (PlaNet) or "categorical" (DreamerV2: `stoch` one-hot
    variables of `classes` classes with straight-through gradients); `head` "reward" learns the reward (the paper), "nc" predicts the next NC
    and a mis-pick logit and computes the paper's reward from them with the known rule; `head_layers`
    linear layers of `hidden` units make the head (LaGarNet's deeper head: more than 3).
    Action conditioning: the transition sees the raw 4-vector, plus `action_fourier` frequencies of sin/cos
    features of it (0: none), plus with `action_local` the encoder's first two feature maps sampled at
    the pick and the place pixel (the effect of a pick is local; horizon 1 only).
    Loss: `*_scale` weight each term (0 switches it off); KL balancing mixes KL(sg(post)||prior) and
    KL(post||sg(prior)) by `kl_balance` with `free_nats` on the batch mean; latent overshooting over
    `overshooting_distance` steps, its scale ramped in over `overshooting_warmup` updates; prior reward
    learning puts the reward loss on prior states too. Sibling groups (a training batch's `siblings.*`
    keys, `clothflat train --siblings_root`) add the head loss on each candidate's prior, weighted like
    the prior reward, and a ranking loss over candidates weighted by `ranking_scale` (head nc):
    `ranking_loss` "pairwise" (logistic on every ordered pair) or "listwise" (cross-entropy between the
    softmax of predicted and of true NC over a group, which weighs the best candidates most).
    Training: `sequence_length` frames per window; augmentation by random 90° rotations and vertical
    flips (images and actions together), `bit_depth` quantisation of RGB and `observation_noise`.
    Acting: `belief` "filter" carries the belief across steps (the default: it flattened better on CPU),
    "reset" re-encodes each observation from a zero belief (the authors' code); CEM with `population` x
    `iterations`, `elite_fraction`, `horizon`, `planner_returns` ("mean" or "best"), `planner_stop_std`
    (stop once the sampling distribution has collapsed below this std or the elites' scores tie; 0 runs
    every iteration); `mask_source` "env" (ClothMaskPick-MPC with the observed mask), "model" (the
    decoded mask, "-fm"), or "none" (plain MPC-CEM); `pick_edge` k > 0 narrows the picks to the mask's
    pixels within k pixels of its outline (the cloth's edges and corners; the whole mask where that band
    is empty; 0 is the paper's whole mask); `planner_dtype` fp32 or bf16 (at horizon 1 the candidates'
    layers in bfloat16, the head's last layer and the scores in float32; longer horizons under autocast);
    `planner_objective` "paper" (the paper's reward of the predicted NC, penalties and bonus included) or,
    with head nc, "gain" (the expected NC gain (1 - P(mis-pick)) (NC' - NC), without the large-action
    penalty that forbids moves the oracle makes); `large_move_cost` (gain only; 0 is off) is a softer
    trust region: the gain less this cost where any action coordinate passes the paper's |a| > 0.7, once
    the predicted NC is at least `large_move_nc` (0: always; large moves gain on crumpled cloth and undo
    the work on nearly flat cloth).
    Dense pick map (`pick_map_scale` > 0, the loss weight; 0 is off): a 1x1 conv on the encoder's second
    feature map predicts, per cell, the NC change that a pick there led to in the data (trained at each
    transition's pick pixel); when acting, CEM's first iteration samples picks around the best cell on the
    mask with std `pick_seed_std` instead of from the whole view (None: the map trains, and shapes the
    encoder, but CEM starts as without one).
    View ensemble (`views` 1, 2, 4 or 8; 1 is off): the observation is also seen under `views` - 1 of the
    image symmetries that training augments with (half turn, flips, quarter turns), each with its own
    belief; a candidate's score is the mean over views of its score with the action carried into each view,
    minus `view_pessimism` times their standard deviation (an error of one view is seldom shared by all,
    so CEM finds fewer actions that only fool the model). The stop rule reads the mean over views.
    `view_screen` M > 0 (views > 1; 0 is off) scores each CEM iteration's samples in the first view only
    and gives the full score over all views to the M best of them, among which the elites are chosen: a
    cheaper planner (the first view's pass and M samples in every view instead of all samples in every
    view) that chooses differently where an elite of the full score is outside the first view's best M.
    Stop rule (`head` nc; off while `stop_gain` is None): when the planned action's predicted NC gain is
    below `stop_gain` and the predicted NC is at least `stop_nc`, the policy stops (a no-op that moves
    nothing; `policy.stopped` says so). With `stop_mask_scale` (the observed cloth mask's pixels per unit of
    NC near flat), the NC that the rule compares with `stop_nc` is the larger of the prediction and the
    mask's pixel count over that scale: nearly flat cloth that the head underrates is left alone too (the
    observed mask is read whatever `mask_source` is; no effect while `stop_gain` is None).
    """

    # I/O variant
    inputs: str = "rgb"
    outputs: str = "rgb"
    # World model
    deter: int = 200
    stoch: int = 30
    hidden: int = 200
    embedding: int = 1024
    cnn_depth: int = 32
    min_std: float = 0.1
    latent: str = "gaussian"
    classes: int = 32
    head: str = "reward"
    head_layers: int = 3
    action_local: bool = False
    action_fourier: int = 0
    # Loss
    observation_scale: float = 1.0
    reward_scale: float = 1.0
    kl_scale: float = 1.0
    kl_balance: float = 0.8
    free_nats: float = 1.0
    overshooting_distance: int = 2
    overshooting_kl_scale: float = 0.1
    overshooting_warmup: int = 1000
    prior_reward_scale: float = 0.1
    ranking_scale: float = 0.0
    ranking_loss: str = "pairwise"
    pick_map_scale: float = 0.0
    # Training
    sequence_length: int = 50
    augment: bool = True
    bit_depth: int = 5
    observation_noise: float = 0.01
    optimizer_lr: float = 1e-3
    optimizer_eps: float = 1e-4
    grad_clip_norm: float = 1000.0
    # Acting
    belief: str = "filter"
    population: int = 5000
    iterations: int = 100
    elite_fraction: float = 0.1
    horizon: int = 1
    planner_returns: str = "mean"
    planner_stop_std: float = 1e-3
    mask_source: str = "env"
    pick_edge: int = 0
    planner_dtype: str = "fp32"
    planner_objective: str = "paper"
    large_move_cost: float = 0.0
    large_move_nc: float = 0.0
    stop_gain: float | None = None
    stop_nc: float = 0.9
    stop_mask_scale: float | None = None
    pick_seed_std: float | None = 0.2
    views: int = 1
    view_screen: int = 0
    view_pessimism: float = 0.0
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def acting_fields(self) -> tuple[str, ...]:
        """Those declared from `belief` to `view_pessimism`: how a trained model plans, not what it learned."""
        names = [f.name for f in fields(self)]
        return tuple(names[names.index("belief"):names.index("view_pessimism") + 1])

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value (also after planner overrides)."""
        choices = {"head": ("reward", "nc"), "latent": ("gaussian", "categorical"), "belief": ("reset", "filter"), "planner_returns": ("mean", "best"),
                   "mask_source": ("env", "model", "none"), "planner_dtype": ("fp32", "bf16"),
                   "planner_objective": ("paper", "gain")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"planet_clothpick {name}={getattr(self, name)!r}; choose one of {allowed}")
        seed_std = () if self.pick_seed_std is None else ("pick_seed_std",)
        self.check_fields(integers={"pick_edge": 0}, positive=seed_std,
                          fractions=("stop_nc", "large_move_cost", "large_move_nc"),
                          ranges={name: (0, math.inf) for name in ("ranking_scale", "pick_map_scale", "view_pessimism")})
        keys = {}
        for name in ("inputs", "outputs"):
            try:
                keys[name] = expand_keys(getattr(self, name))
            except ValueError as err:
                raise ValueError(f"planet_clothpick {name}={getattr(self, name)!r}: {err}") from None
        input_keys, output_keys = keys["inputs"], keys["outputs"]
        if not set(input_keys) <= {"rgb", "depth"}:
            raise ValueError(f"planet_clothpick inputs={self.inputs!r}: use rgb, depth or rgbd")
        if self.mask_source == "model" and "mask" not in output_keys:
            raise ValueError("mask_source='model' needs a decoded mask: add 'mask' to outputs")
        if not isinstance(self.action_fourier, int) or not 0 <= self.action_fourier <= 16:
            raise ValueError(f"planet_clothpick action_fourier={self.action_fourier!r} must be an integer in [0, 16]")
        if self.action_local and self.horizon != 1:
            raise ValueError(f"planet_clothpick action_local=True plans at horizon 1 only, got horizon={self.horizon}"
                             " (later steps have no observation to read features from)")
        if self.stop_gain is not None:
            self.check_fields(ranges={"stop_gain": (-1, 1)})
            if self.head != "nc":
                raise ValueError(f"planet_clothpick stop_gain needs head='nc' (it predicts NC), got head={self.head!r}")
        if self.planner_objective == "gain" and self.head != "nc":
            raise ValueError(f"planet_clothpick planner_objective='gain' needs head='nc' (it predicts NC), "
                             f"got head={self.head!r}")
        if self.large_move_cost and self.planner_objective != "gain":
            raise ValueError(f"planet_clothpick large_move_cost={self.large_move_cost} weighs the gain objective: it "
                             f"needs planner_objective='gain', got {self.planner_objective!r}")
        if self.ranking_scale > 0 and self.head != "nc":
            raise ValueError(f"planet_clothpick ranking_scale={self.ranking_scale} ranks predicted NC: it needs "
                             f"head='nc', got head={self.head!r}")
        if self.ranking_loss not in RANKING_LOSSES:
            raise ValueError(f"planet_clothpick ranking_loss={self.ranking_loss!r}: choose one of {RANKING_LOSSES}")
        if self.pick_edge and self.mask_source == "none":
            raise ValueError(f"planet_clothpick pick_edge={self.pick_edge} narrows the mask: it needs a "
                             f"mask_source, got mask_source='none'")
        if self.views not in (1, 2, 4, 8) or isinstance(self.views, bool):
            raise ValueError(f"planet_clothpick views={self.views!r}: choose one of (1, 2, 4, 8)")
        if self.stop_mask_scale is not None:
            self.check_fields(positive=("stop_mask_scale",))
        positive = {"sequence_length": 2, "population": 2, "iterations": 1, "horizon": 1, "deter": 1, "stoch": 1,
                    "classes": 2, "head_layers": 1, "hidden": 1, "embedding": 1, "cnn_depth": 1, "bit_depth": 1,
                    "overshooting_distance": 0, "overshooting_warmup": 0, "seed": 0}
        self.check_fields(integers=positive, fractions=("kl_balance", "elite_fraction"),
                          positive=("min_std", "optimizer_lr", "optimizer_eps", "grad_clip_norm", "elite_fraction"),
                          ranges={name: (0, math.inf) for name in (
                              "observation_scale", "reward_scale", "kl_scale", "free_nats", "overshooting_kl_scale",
                              "prior_reward_scale", "observation_noise", "planner_stop_std")})
        self.check_fields(integers={"view_screen": 0})
        elites = CEMConfig(self.population, self.iterations, self.elite_fraction).elites
        if 0 < self.view_screen < elites:
            raise ValueError(f"planet_clothpick view_screen={self.view_screen} keeps fewer samples than CEM's "
                             f"{elites} elites (population {self.population} x elite_fraction {self.elite_fraction}):"
                             f" use 0 (off) or at least {elites}")
        if self.bit_depth > 8:
            raise ValueError(f"planet_clothpick bit_depth={self.bit_depth} must be at most 8 (the images' bits)")

    @property
    def input_keys(self) -> tuple[str, ...]:
        return expand_keys(self.inputs)

    @property
    def output_keys(self) -> tuple[str, ...]:
        return expand_keys(self.outputs)

    @property
    def image_keys_needed(self) -> tuple[str, ...]:
        """Dataset image keys the model reads (inputs, outputs, and the mask when planning uses it)."""
        keys = dict.fromkeys(self.input_keys + self.output_keys + (("mask",) if self.mask_source == "env" else ()))
        return tuple(keys)

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, eps=self.optimizer_eps, grad_clip_norm=self.grad_clip_norm)


def acting_settings(config: PlaNetClothPickConfig) -> dict:
    """The acting settings of `config`, for acting another checkpoint as this one does (`clothflat eval
    --planner`)."""
    return {name: getattr(config, name) for name in config.acting_fields()}
