"""Can a trained model rank the actions available in one state? The planner's real question.

For eval-bank states of the given tiers, draws candidate pick-and-places (mask-random and small-drag
ones in turn, so picks lie on the cloth, and the oracle's action), simulates every candidate from the same
state for its true paper reward and NC change, and compares the model's one-step predictions (reset
belief) by Spearman correlation within each state: the planner's score against the true reward, and the
head's output (next NC, or the reward) and the expected NC gain (the objective of
`planner_objective=gain`) against the true NC change. It also gives the true reward and NC change of the
model's favourites (by the paper's reward and by the expected gain) against the mean and the best
candidate, and the true NC change of the action its own CEM plans there; the head's Spearman and the gain
pick's NC change carry ± their standard error over states. Prints one row per checkpoint; a
checkpoint spec `A+B` is an ensemble, scored by the mean (or, with `--ensemble min`, the minimum) of its
members' scores and heads.

    python experiments/rank_check.py outputs/cpu-small-nc/checkpoints/last outputs/cpu-small-reward/checkpoints/last
    python experiments/rank_check.py A B A+B --ensemble min
    python experiments/rank_check.py pretrained:cpu-small --planner views=4   # the view ensemble's ranking
    python experiments/rank_check.py outputs/v3-8280/runs/vsf-s0 --tiers 1 2 3 4   # VSF (its score is its head)
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from clothflat.data.lerobot_io import observation_to_lerobot  # noqa: E402
from clothflat.env import ClothFlattenEnv, load_states  # noqa: E402
from clothflat.eval.report import spearman  # noqa: E402
from clothflat.eval.runner import make_actor  # noqa: E402
from clothflat.experts import make_policy  # noqa: E402
from clothflat.cli import key_values  # noqa: E402
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import expected_gain  # noqa: E402
from clothflat.table import print_table  # noqa: E402


def simulate(env: ClothFlattenEnv, state: dict, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True paper reward and NC change of each candidate, each from `state`."""
    rewards, changes = [], []
    for action in candidates:
        _, info = env.reset(options={"state": state})
        _, reward, _, _, after = env.step(action)
        rewards.append(reward), changes.append(after["nc"] - info["nc"])
    return np.array(rewards), np.array(changes)


@torch.no_grad()
def predict(policy, obs: dict, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planner's score, the head's first output (next NC or reward) and the planner's objective under
    `planner_objective=gain` (NaN without an NC head) for each candidate. VSF's score, the cloth pixels of
    its predicted mask, stands for its head too."""
    policy.reset()
    if hasattr(policy, "coverage_scorer"):
        batch = {k: v[:1] for k, v in observation_to_lerobot(obs).items() if isinstance(v, torch.Tensor)}
        actions = torch.as_tensor(candidates, dtype=torch.float32)[:, None]
        score = policy.coverage_scorer(policy.frames(batch)[:, 0])(actions)
        return score.numpy(), score.numpy(), np.full(len(score), np.nan)
    encoded = policy.encode_observation(observation_to_lerobot(obs), policy.config.views)
    state = policy.posterior(encoded)
    actions = torch.as_tensor(candidates, dtype=torch.float32)[:, None]
    score = policy.view_scorer(state, encoded)(actions).numpy()
    heads = policy.view_heads(state, encoded, actions)  # (views, N, outputs): means over views, like the planner's
    if policy.config.head != "nc":
        return score, heads[..., 0].mean(0).numpy(), np.full(len(score), np.nan)
    gain = expected_gain(policy.model.head(state.features())[:, :1], heads).mean(0)
    return score, heads[..., 0].mean(0).numpy(), gain.numpy()


def mean_cell(values: list[float], sign: bool = True, se: bool = False) -> str:
    """The mean (with its sign; with `se`, ± its standard error over states, which says how far two
    checkpoints' means may differ by chance), or '-' where it is undefined (NaN: a reward head, an ensemble)."""
    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean())
    if not np.isfinite(mean):
        return "-"
    text = f"{mean:+.3f}" if sign else f"{mean:.3f}"
    return f"{text} ± {values.std(ddof=1) / np.sqrt(len(values)):.3f}" if se and len(values) > 1 else text


def planned_change(env: ClothFlattenEnv, state: dict, actors: list, obs: dict, info: dict) -> float:
    """The true NC change of the action the checkpoint's own planner (its CEM, its acting settings, from a
    fresh belief) picks in this state: the search's favourite, not the favourite of a candidate list."""
    actor = actors[0]
    actor.reset()
    action = np.asarray(actor(obs, info), dtype=np.float64)
    if getattr(actor, "stopped", False):
        return 0.0  # the stop rule leaves the cloth alone
    _, before = env.reset(options={"state": state})
    _, _, _, _, after = env.step(action)
    return after["nc"] - before["nc"]


def predict_spec(actors: list, obs: dict, candidates: np.ndarray, combine: str) -> tuple[np.ndarray, ...]:
    """`predict` for one checkpoint or an ensemble: members' scores and heads combined by mean or min."""
    predictions = zip(*(predict(actor.policy, obs, candidates) for actor in actors))
    reduce = np.mean if combine == "mean" else np.min
    return tuple(reduce(p, axis=0) for p in predictions)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--tiers", type=int, nargs="+", default=[2, 3, 4])
    parser.add_argument("--per-tier", type=int, default=4)
    parser.add_argument("--candidates", type=int, default=31, help="mask-random candidates (plus the oracle's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ensemble", choices=("mean", "min"), default="mean",
                        help="how an A+B spec combines its members' predictions")
    parser.add_argument("--planner", nargs="*", default=[], metavar="KEY=VALUE",
                        help="acting overrides for every checkpoint, e.g. views=4 population=500 iterations=10")
    args = parser.parse_args()
    for name, value, least in (("--per-tier", args.per_tier, 1), ("--candidates", args.candidates, 2)):
        if value < least:
            parser.error(f"{name} {value}: at least {least}")
    overrides = key_values(args.planner)
    bank, env = load_states("eval"), ClothFlattenEnv()
    unknown = sorted(set(args.tiers) - set(bank.tier.tolist()))
    if unknown:
        parser.error(f"--tiers {unknown}: the eval bank's tiers are {sorted(set(bank.tier.tolist()))}")
    states = [int(i) for t in args.tiers for i in np.flatnonzero(bank.tier == t)[: args.per_tier]]
    loaded = {path: make_actor(path, args.seed, **overrides) for spec in args.checkpoints for path in spec.split("+")}
    actors = [[loaded[path] for path in spec.split("+")] for spec in args.checkpoints]
    rows = {path: {"rho_reward": [], "rho_change": [], "reward": [], "change": [], "gain_change": [],
                   "rho_gain": [], "planned": []} for path in args.checkpoints}
    reference = {"mean": [], "best": [], "oracle": []}
    for k, index in enumerate(tqdm(states, desc="states", unit="state")):
        obs, info = env.reset(options={"state": bank[index]})
        samplers = [make_policy(name, seed=args.seed + k) for name in ("mask-random", "small-drag")]
        candidates = [samplers[j % 2](obs, info) for j in range(args.candidates)]
        candidates.append(make_policy("oracle", seed=args.seed)(obs, info))
        candidates = np.clip(np.array(candidates, dtype=np.float64), -1, 1)
        reward, change = simulate(env, bank[index], candidates)
        for name, value in (("mean", (reward.mean(), change.mean())), ("best", (reward.max(), change.max())),
                            ("oracle", (reward[-1], change[-1]))):
            reference[name].append(value)
        for path, actor in zip(args.checkpoints, actors):
            score, head, gain = predict_spec(actor, obs, candidates, args.ensemble)
            favourite = int(np.argmax(score))
            row = rows[path]
            has_gain = np.isfinite(gain).all()
            row["gain_change"].append(change[int(np.argmax(gain))] if has_gain else np.nan)
            row["rho_gain"].append(spearman(gain, change) if has_gain else np.nan)
            row["rho_reward"].append(spearman(score, reward)), row["rho_change"].append(spearman(head, change))
            row["reward"].append(reward[favourite]), row["change"].append(change[favourite])
            row["planned"].append(planned_change(env, bank[index], actor, obs, info) if len(actor) == 1 else np.nan)
    print(f"{len(states)} states (tiers {args.tiers}), {args.candidates} candidates + the oracle's each")
    table = [(f"({name} candidate)", "-", "-", f"{np.mean([v[0] for v in values]):.3f}",
              f"{np.mean([v[1] for v in values]):+.3f}") for name, values in reference.items()]
    table += [(p, f"{np.mean(r['rho_reward']):.3f}",
               mean_cell(r["rho_change"], sign=False, se=True), f"{np.mean(r['reward']):.3f}",
               f"{np.mean(r['change']):+.3f}", mean_cell(r["rho_gain"], sign=False), mean_cell(r["gain_change"], se=True),
               mean_cell(r["planned"])) for p, r in rows.items()]
    table = [row if len(row) == 8 else (*row, "-", "-", "-") for row in table]
    print_table(["checkpoint", "Spearman score~reward", "Spearman head~ΔNC", "true reward of pick",
                 "true ΔNC of pick", "Spearman gain~ΔNC", "true ΔNC of gain pick", "true ΔNC of CEM's plan"], table)


if __name__ == "__main__":
    main()
