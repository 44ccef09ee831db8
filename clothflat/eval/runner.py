"""Roll a policy out from bank states and record NC, NI, success, mis-picks and inference time."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.data.view import IMAGE as VIEW_IMAGE
from clothflat.data.view import STATE as VIEW_STATE
from clothflat.data.view import view_state
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.config import DEFAULT_PHYSICS, physics_name_or_none, task_framing
from clothflat.experts import POLICIES, make_policy
from clothflat.jsonfiles import read_json
from clothflat.policies import (DreamerPolicy, PixelSACPolicy, PlaNetClothPickPolicy, SLACPolicy, TransporterPolicy,
                                VCDPolicy, VSFPolicy)
from clothflat.policies.pretrained import is_pretrained, resolve_pretrained, shipped_models
from clothflat.threads import share_cores

NO_OP = "no-op"  # do nothing: the initial NC, the reference row of every table
OWN_POLICIES = {cls.name: cls for cls in (PlaNetClothPickPolicy, DreamerPolicy, PixelSACPolicy, SLACPolicy,
                                          TransporterPolicy, VCDPolicy, VSFPolicy)}


def apply_acting(config, overrides: dict) -> None:
    """Set acting settings (`--planner KEY=VALUE`) on a policy config and check it; a field that shapes or
    trains the model, an unknown one or a bad value is refused by name."""
    settings = config.acting_fields()
    for key, value in overrides.items():
        if key not in settings:
            why = "no such field" if not hasattr(config, key) else "it shapes or trains the model, not how it acts"
            raise ValueError(f"planner option {key}={value!r}: {why}; {config.type}'s acting settings: "
                             f"{', '.join(settings) or 'none'}")
        setattr(config, key, value)
    config.check()


class PolicyActor:
    """One of clothflat's own policies (planet_clothpick, dreamer, pixel_sac, slac, transporter, vcd, vsf), as it is in memory,
    acting through `select_action`."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self) -> None:
        self.policy.reset()

    @property
    def stopped(self) -> bool:
        """Whether the last action was the policy's stop (the cloth is left alone)."""
        return getattr(self.policy, "stopped", False)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        return self.policy.select_action(observation_to_lerobot(obs))[0].cpu().numpy()


class CheckpointActor(PolicyActor):
    """A trained checkpoint of one of clothflat's own policy types, with planner (config field) overrides.
    `seed` is the config's `seed`, which seeds the planner's random stream where the policy has one."""

    def __init__(self, path: str | Path, device: str = "cpu", seed: int = 0, **overrides):
        try:
            self.policy = OWN_POLICIES[checkpoint_type(path)].from_pretrained(Path(path))
        except ValueError:
            raise
        except Exception as err:  # noqa: BLE001 - safetensors, draccus and torch each raise their own types
            raise ValueError(f"checkpoint {path} cannot be loaded ({type(err).__name__}: {err})") from None
        config = self.policy.config
        apply_acting(config, overrides)
        if hasattr(config, "seed"):
            config.seed = seed
        config.device = device
        self.policy = self.policy.to(device).eval()
        # an RSSM counts its dynamics (what planning runs), SLAC its latent model, a model-free policy itself
        model = getattr(self.policy, "model", self.policy)
        acting = getattr(model, "transition", model)
        self.parameters = sum(p.numel() for p in acting.parameters())


class StockActor:
    """A stock LeRobot policy checkpoint (TD-MPC, ACT, ...) trained by `clothflat train` on a view of the
    data (clothflat.data.view): it sees the RGB image as `observation.image` and [NC, step / 20] as
    `observation.state`, through the checkpoint's own pre- and post-processors."""

    OPTIONS = ("mask_pick",)  # `--planner` options a stock checkpoint takes

    def __init__(self, path: str | Path, device: str = "cpu", seed: int = 0, mask_pick: bool = False):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        config = PreTrainedConfig.from_pretrained(path)
        image = config.input_features.get(VIEW_IMAGE)
        if image is None or tuple(image.shape) != (3, 64, 64):
            raise ValueError(f"{path}: a {config.type} checkpoint acts here only from a 64x64 RGB "
                             f"{VIEW_IMAGE} (a clothflat rgb view); its inputs are {sorted(config.input_features)}")
        config.device = device
        self.policy = get_policy_class(config.type).from_pretrained(path, config=config).to(device).eval()
        self.pre, self.post = make_pre_post_processors(config, pretrained_path=str(path))
        self.parameters = sum(p.numel() for p in self.policy.parameters())
        self.seed, self.step = seed, 0
        self.mask: np.ndarray | None = None
        if mask_pick:
            if config.type != "tdmpc":
                raise ValueError(f"mask_pick restricts a planner's samples: {config.type} does not plan")
            self._restrict_picks_to_mask()

    def _restrict_picks_to_mask(self) -> None:
        """ClothMaskPick for TD-MPC's own CEM: a sampled sequence whose first pick (unnormalised by the
        checkpoint's post-processor) is off the current observation's cloth mask gets no value, so it is
        never an elite (unless no sample is on the mask)."""
        import torch

        from clothflat.planning.cem import on_mask

        value_of = self.policy.estimate_value

        def estimate_value(z, actions):  # actions (horizon, samples, batch, 4), the policy's normalised space
            value = value_of(z, actions)
            picks = self.post(actions[0].reshape(-1, 4))[:, :2].to(value.device)
            on = on_mask(picks, torch.from_numpy(self.mask).to(value.device)).reshape(value.shape)
            return value.masked_fill(~on, -1e9) if bool(on.any()) else value

        self.policy.estimate_value = estimate_value

    def reset(self) -> None:
        """A new episode: the policy's queues cleared, the clock at 0, torch's generator at the seed (the
        stock planners sample from it)."""
        import torch

        self.policy.reset()
        self.step = 0
        torch.manual_seed(self.seed)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        import torch

        image = torch.from_numpy(np.ascontiguousarray(obs["rgb"])).permute(2, 0, 1).float()[None] / 255.0
        state = torch.from_numpy(view_state(info["nc"], self.step))[None]
        self.step += 1
        self.mask = np.asarray(obs["mask"], bool)
        with torch.no_grad():
            action = self.post(self.policy.select_action(self.pre({VIEW_IMAGE: image, VIEW_STATE: state})))
        return np.clip(action[0].cpu().numpy().astype(np.float64), -1, 1)


def checkpoint_type(model_dir: Path) -> str:
    """The policy type named in a checkpoint's config.json."""
    return read_json(Path(model_dir) / "config.json").get("type", "")


def checkpoint_dir(spec: str) -> Path | None:
    """The model folder of a checkpoint spec (`pretrained:NAME`, a training run's folder (its last
    checkpoint), a checkpoint folder or its pretrained_model), or None for a scripted name or `no-op`; a
    path that does not exist or holds no checkpoint is refused."""
    if is_pretrained(spec):
        return resolve_pretrained(spec)
    if spec == NO_OP or spec in POLICIES:
        return None
    path = Path(spec)
    if not path.exists():
        raise ValueError(f"no checkpoint at {spec!r} (and it is no policy name: use a scripted policy "
                         f"({', '.join(sorted(POLICIES))}), {NO_OP!r}, or pretrained:NAME "
                         f"({', '.join(shipped_models()) or 'none shipped'}))")
    if (path / "checkpoints" / "last").exists():  # a training run's folder: its last checkpoint
        path = path / "checkpoints" / "last"
    path = path / "pretrained_model" if (path / "pretrained_model").exists() else path
    if not (path / "config.json").is_file():
        raise ValueError(f"{spec!r} is no checkpoint (no config.json in {path}): give a run's folder, its "
                         f"checkpoints/<step> or pretrained_model, or pretrained:NAME")
    return path


def check_model_task(model_dir: Path, task: str) -> None:
    """Refuse a checkpoint trained at another camera framing than the task `task`'s: its pixels and actions
    mean other places on the table. A checkpoint that records no task (one from before clothflat 1.0, or a
    stock LeRobot one) is taken as trained at the close framing of those versions, with a warning; one of
    the same framing at other physics (v1 and v2) is evaluated with a warning."""
    trained = read_json(Path(model_dir) / "config.json").get("trained_task")
    framing, mine = task_framing(trained), task_framing(task)
    said = f"task {trained}" if trained else "no task (a checkpoint from before clothflat 1.0: the close framing)"
    if "custom" not in (framing, mine) and framing != mine:
        raise ValueError(f"{model_dir} was trained at {said}, {framing} framing; task {task} is seen at the {mine} "
                         f"framing, where its images and actions mean other places: evaluate it with "
                         f"--task {'v2' if framing == 'close' else 'v3'} (or train it on data of task {task})")
    if trained is None or physics_name_or_none(trained) != physics_name_or_none(task):
        warnings.warn(f"{model_dir} records {said}; evaluating it at task {task}", stacklevel=2)


def make_actor(spec: str, seed: int, device: str = "cpu", /, **overrides):
    """A scripted policy by name, `no-op`, a checkpoint folder (pretrained_model or its parent) or a
    shipped model (`pretrained:NAME`), seeded by `seed` (a checkpoint's planner too). Planner overrides
    apply to checkpoints only."""
    if "seed" in overrides:
        raise ValueError(f"planner option seed={overrides['seed']!r}: the seed is the evaluation's own (--seed)")
    model_dir = checkpoint_dir(spec)
    if model_dir is not None and checkpoint_type(model_dir) not in OWN_POLICIES:
        unknown = sorted(set(overrides) - set(StockActor.OPTIONS))
        if unknown:
            raise ValueError(f"planner options {unknown} apply to clothflat's own checkpoints only "
                             f"(a stock checkpoint takes {', '.join(StockActor.OPTIONS)})")
        return StockActor(model_dir, device, seed, **overrides)
    if model_dir is not None:
        return CheckpointActor(model_dir, device, seed, **overrides)
    if overrides:
        raise ValueError(f"planner options {sorted(overrides)} apply to checkpoints only, not to {spec!r}")
    if spec == NO_OP:
        return None
    return make_policy(spec, seed=seed)


def planet_actor(spec: str, purpose: str, **overrides) -> CheckpointActor:
    """The actor of a planet_clothpick checkpoint (seed 0); anything else is refused, saying that `purpose`
    reads its world model."""
    actor = make_actor(spec, 0, **overrides)
    if getattr(getattr(actor, "policy", None), "name", None) != "planet_clothpick":
        raise ValueError(f"{spec!r} is not a planet_clothpick checkpoint: {purpose} reads its world model")
    return actor


def rollout(env: ClothFlattenEnv, actor, state: dict, steps: int) -> dict:
    """One episode: NC and NI per step (index 0 = start), successes, mis-picks, seconds per action, and
    `stop`: the step at which the policy stopped (None if it never did). A stop ends the episode: the
    cloth is left alone and the remaining steps keep its NC; it is not a mis-pick."""
    obs, info = env.reset(options={"state": state})
    if actor is not None and hasattr(actor, "reset"):
        actor.reset()
    nc, ni, success, mispick, seconds, actions = [info["nc"]], [info["ni"]], [info["success"]], [], [], []
    stop = None
    for step in range(steps):
        if actor is not None and stop is None:
            t0 = time.perf_counter()
            action = np.asarray(actor(obs, info), dtype=np.float64)
            seconds.append(time.perf_counter() - t0)
            if getattr(actor, "stopped", False):
                stop = step
            else:
                obs, _, _, _, info = env.step(action)
                nc.append(info["nc"]), ni.append(info["ni"]), success.append(info["success"])
                mispick.append(info["mispick"]), actions.append(action.tolist())
                continue
        nc.append(nc[-1]), ni.append(ni[-1]), success.append(success[-1])  # nothing moves
    return {"nc": nc, "ni": ni, "success": success, "mispick": mispick, "seconds": seconds, "actions": actions,
            "stop": stop}


def training_evaluator(episodes: int, steps: int = 20, states: str = "eval", physics: str = DEFAULT_PHYSICS):
    """`train(evaluate=...)`'s callback for `--eval_freq`: the policy being trained acts on the first
    `episodes` states of `states` (tiers in turn; a named split is `physics`' bank) for `steps` steps at
    `physics`; it returns the mean NC at the start and at the end, and the share of episodes it stopped."""
    bank = load_states(states, physics)
    indices = select_states(bank, episodes)

    def evaluate(policy, step: int) -> dict:
        env = ClothFlattenEnv(ClothConfig.for_physics(physics))
        try:
            runs = [rollout(env, PolicyActor(policy), bank[i], steps) for i in indices]
        finally:
            env.close()
        return {"episodes": len(runs), "nc0": float(np.mean([r["nc"][0] for r in runs])),
                f"nc@{steps}": float(np.mean([r["nc"][-1] for r in runs])),
                "stopped": float(np.mean([r["stop"] is not None for r in runs]))}

    return evaluate


def select_states(bank, episodes: int | None) -> list[int]:
    """The first `episodes` bank states (all with None) spread over the tiers (round robin, lowest index
    first)."""
    if episodes is not None and episodes < 1:
        raise ValueError(f"episodes={episodes}: at least 1 (or all of the bank)")
    order = []
    queues = {t: list(np.flatnonzero(bank.tier == t)) for t in sorted(set(bank.tier.tolist()))}
    while any(queues.values()):
        for t in queues:
            if queues[t]:
                order.append(int(queues[t].pop(0)))
    return order[:episodes]


def run_episodes(spec: str, indices: list[int], states: str, steps: int, seed: int, device: str,
                 overrides: dict, label: str | None = None, physics: str = DEFAULT_PHYSICS) -> list[dict]:
    """Worker: one env (at the `physics` preset) and one actor for a list of bank indices; `label` names its
    progress bar."""
    share_cores()  # in a Ray task: torch threads = the task's CPUs (a no-op elsewhere)
    bank = load_states(states, physics)
    env = ClothFlattenEnv(ClothConfig.for_physics(physics))
    try:
        shared = make_actor(spec, seed, device, **overrides) if checkpoint_dir(spec) is not None else None
        results = []
        for i in tqdm(indices, desc=f"eval {label or Path(spec).name}", unit="episode", leave=False):
            actor = shared if shared is not None else make_actor(spec, seed + i, device, **overrides)
            results.append({"bank_index": i, "instance": int(bank.instance[i]), "tier": int(bank.tier[i]),
                            **rollout(env, actor, bank[i], steps)})
        return results
    finally:
        env.close()
