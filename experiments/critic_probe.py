"""What do an actor-critic baseline's critics think of picks on the cloth against picks off it?

For the first N states of a bank (spread over the tiers), reads a pixel_sac checkpoint's critics (CURL-SAC,
DrQ-SAC or IQL: the minimum of the twin Q networks, no augmentation) on: `--samples` pick-and-places with the
pick on an observed-mask pixel, as many with the pick off the mask (the same drags, uniform in
[-`drag`, `drag`] per axis, the place clipped to the view), the stop (a pick-and-place at the view's corner
farthest from the cloth: what the data's experts store when they judge the cloth flat), the oracle's action,
and the actor's own (its mode, before any `mask_pick` projection). Prints one row per tier and one for all:
the mean Q of each kind, how often the best on-mask pick outscores the best off-mask one and the stop, and
how often the actor's own pick lies on the cloth. A critic that prefers off-cloth picks or the stop teaches
its actor to do nothing (docs/baselines.md, "The critics' view").

    python experiments/critic_probe.py outputs/bv3/runs/iql-s0/checkpoints/last --states eval --episodes 50
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from clothflat.data.lerobot_io import observation_to_lerobot  # noqa: E402
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states  # noqa: E402
from clothflat.env.config import DEFAULT_PHYSICS  # noqa: E402
from clothflat.eval.runner import check_model_task, checkpoint_dir, checkpoint_type, select_states  # noqa: E402
from clothflat.experts import make_policy  # noqa: E402
from clothflat.planning.cem import on_mask, pixel_centres  # noqa: E402
from clothflat.policies import PixelSACPolicy  # noqa: E402
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import (batch_images, no_op_action,  # noqa: E402
                                                                           observed_mask)
from clothflat.policies.planet_clothpick.world_model import to_model_images  # noqa: E402
from clothflat.table import print_table  # noqa: E402

KINDS = ("on", "off", "stop", "oracle", "actor")


def drawn_actions(mask: torch.Tensor, samples: int, drag: float, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """`samples` pick-and-places (N, 4) picked on the mask's pixel centres and as many off them, with the same
    drags; the places clipped to the view."""
    drags = torch.from_numpy(rng.uniform(-drag, drag, (samples, 2))).float()
    out = {}
    for kind, pixels in (("on", mask), ("off", ~mask)):
        centres = pixel_centres(pixels)
        picks = centres[torch.from_numpy(rng.integers(0, len(centres), samples))]
        out[kind] = torch.cat([picks, (picks + drags).clamp(-1, 1)], dim=1)
    return out


@torch.no_grad()
def probe_state(policy: PixelSACPolicy, obs: dict, info: dict, samples: int, drag: float,
                rng: np.random.Generator, seed: int) -> dict:
    """The critics' values of each kind of action in one observed state, and where the actor picks."""
    batch = observation_to_lerobot(obs)
    mask = observed_mask(batch)
    images = to_model_images(batch_images(batch, ("rgb",)))["rgb"][:, 0]
    features = policy.critic.encoder(images)
    actions = drawn_actions(mask, samples, drag, rng)
    actions["stop"] = no_op_action(mask, "cpu")
    actions["oracle"] = torch.as_tensor(np.asarray(make_policy("oracle", seed=seed)(obs, info)), dtype=torch.float32)[None]
    actions["actor"] = policy.actor(features, sample=False)[0]
    q = {kind: torch.min(*policy.critic.q(features.expand(len(a), -1), a)).numpy() for kind, a in actions.items()}
    return {"q": q, "actor_on_mask": bool(on_mask(actions["actor"][:, :2], mask)[0])}


def summary(rows: list[dict]) -> tuple:
    """Mean Q per kind, the shares of states where the best on-mask pick beats the best off-mask one and the
    stop, and the share of states where the actor picks on the cloth."""
    mean = [f"{np.mean([r['q'][k].mean() for r in rows]):+.3f}" for k in KINDS]
    on_beats_off = np.mean([r["q"]["on"].max() > r["q"]["off"].max() for r in rows])
    on_beats_stop = np.mean([r["q"]["on"].max() > r["q"]["stop"][0] for r in rows])
    actor_on = np.mean([r["actor_on_mask"] for r in rows])
    return (len(rows), *mean, f"{on_beats_off:.2f}", f"{on_beats_stop:.2f}", f"{actor_on:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", help="a pixel_sac checkpoint (RUN/checkpoints/last)")
    parser.add_argument("--states", default="eval", help="a bank: eval, dev or BANK.npz[:split]")
    parser.add_argument("--episodes", type=int, default=50, help="the first N states, spread over the tiers")
    parser.add_argument("--samples", type=int, default=64, help="on-mask and off-mask pick-and-places per state")
    parser.add_argument("--drag", type=float, default=0.4, help="the drags' half-range per axis")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    try:
        path = checkpoint_dir(args.checkpoint)
        if path is None or checkpoint_type(path) != PixelSACPolicy.name:
            raise ValueError(f"{args.checkpoint!r} is no pixel_sac checkpoint (CURL-SAC, DrQ-SAC or IQL): the "
                             f"probe reads Q(observation, action) critics")
        check_model_task(path, DEFAULT_PHYSICS)
    except ValueError as err:
        parser.error(str(err))
    policy = PixelSACPolicy.from_pretrained(path).eval()
    bank = load_states(args.states, DEFAULT_PHYSICS)
    env, rng = ClothFlattenEnv(ClothConfig.for_physics(DEFAULT_PHYSICS)), np.random.default_rng(args.seed)
    by_tier: dict[int, list[dict]] = {}
    try:
        for index in tqdm(select_states(bank, args.episodes), desc="critic probe", unit="state"):
            obs, info = env.reset(options={"state": bank[index]})
            row = probe_state(policy, obs, info, args.samples, args.drag, rng, args.seed)
            by_tier.setdefault(int(bank.tier[index]), []).append(row)
    finally:
        env.close()
    print(f"{args.checkpoint} ({policy.config.variant}, {int(policy.updates)} updates) on {args.states}")
    header = ["tier", "states", *(f"Q {k}" for k in KINDS), "best on > best off", "best on > stop", "actor on cloth"]
    rows = [(f"tier {t}", *summary(r)) for t, r in sorted(by_tier.items())]
    print_table(header, rows + [("all", *summary([r for rs in by_tier.values() for r in rs]))])


if __name__ == "__main__":
    main()
