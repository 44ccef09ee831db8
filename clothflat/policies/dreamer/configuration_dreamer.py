"""Configuration of the Dreamer baseline (registered with LeRobot as `dreamer`)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from clothflat.policies.planet_clothpick.configuration_planet_clothpick import PlaNetClothPickConfig


@PreTrainedConfig.register_subclass("dreamer")
@dataclass
class DreamerConfig(PlaNetClothPickConfig):
    """Dreamer (Hafner et al., 2020): PlaNet-ClothPick's world model, trained the same way, plus an actor and
    a value learned on imagined rollouts of `imagination_horizon` steps from the batch's posterior states.

    The actor is a tanh-squashed Gaussian over the 4-d action (`actor_hidden` units, `actor_layers`
    layers); its loss is the negative λ-return (`discount`, `return_lambda`) back-propagated through the
    frozen world model, and the value regresses the same returns. `latent` "gaussian" is Dreamer-N,
    "categorical" Dreamer-cat (DreamerV2's one-hot latents). Rewards in imagination come from the head:
    the learned reward (head "reward") or the paper's rule on the predicted NC and mis-pick (head "nc").
    `controller` "actor" acts with the actor's mode (its pick moved onto the observed cloth mask with
    `mask_pick`); "cem" plans with ClothMaskPick-MPC on the world model (every planet_clothpick acting field
    applies). Imagination has no terminal: Dreamer has no continuation head here. Every other field is
    planet_clothpick's.
    """

    imagination_horizon: int = 15
    discount: float = 0.99
    return_lambda: float = 0.95
    actor_hidden: int = 400
    actor_layers: int = 4
    value_hidden: int = 400
    value_layers: int = 3
    actor_lr: float = 8e-5
    value_lr: float = 8e-5
    controller: str = "actor"
    mask_pick: bool = False

    def acting_fields(self) -> tuple[str, ...]:
        """planet_clothpick's (for `controller` "cem"), the controller and the actor's mask projection."""
        return (*super().acting_fields(), "controller", "mask_pick")

    def check(self) -> None:
        """planet_clothpick's checks, then Dreamer's fields, each refused by name and value."""
        super().check()
        if self.controller not in ("actor", "cem"):
            raise ValueError(f"dreamer controller={self.controller!r}; choose one of ('actor', 'cem')")
        if not isinstance(self.mask_pick, bool):
            raise ValueError(f"dreamer mask_pick={self.mask_pick!r} must be true or false")
        if self.action_local:
            raise ValueError("dreamer action_local=True: imagined steps have no observation to sample features from")
        self.check_fields(integers={name: 1 for name in ("imagination_horizon", "actor_hidden", "actor_layers",
                                                          "value_hidden", "value_layers")},
                          fractions=("discount", "return_lambda"), positive=("actor_lr", "value_lr"))
