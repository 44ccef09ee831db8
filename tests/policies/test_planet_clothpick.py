import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.planning import CEMConfig, cem_plan, on_mask
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.planet_clothpick.rssm import RSSMState, balanced_kl
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

TINY = dict(cnn_depth=8, embedding=256, deter=32, stoch=8, hidden=32, sequence_length=4, population=300,
            iterations=6, overshooting_warmup=1)


def _tiny_flags(dataset, *flags) -> list[str]:
    """`clothflat train` flags for the TINY model on `dataset` on the CPU, plus `flags`."""
    return [f"--dataset.root={dataset}", "--policy.device=cpu", *(f"--policy.{k}={v}" for k, v in TINY.items()), *flags]


def _train_tiny(dataset, out, *flags):
    """Train the TINY model into `out` and return its last checkpoint folder."""
    train(parse_train_flags(_tiny_flags(dataset, f"--output_dir={out}", *flags)), progress=False)
    return out / "checkpoints" / "last"


def _policy(**overrides):
    torch.manual_seed(0)
    return PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **{**TINY, **overrides}))


def test_kl_balancing_stops_gradients_on_the_right_side():
    def grads(alpha):
        post_mean = torch.zeros(4, 3, requires_grad=True)
        prior_mean = torch.ones(4, 3, requires_grad=True)
        std = torch.ones(4, 3)
        loss, _ = balanced_kl(RSSMState(None, None, post_mean, std), RSSMState(None, None, prior_mean, std),
                              alpha, free_nats=0.0)
        loss.backward()
        return post_mean.grad.abs().sum(), prior_mean.grad.abs().sum()

    post_g, prior_g = grads(1.0)  # only KL(sg(post) || prior): trains the prior alone
    assert post_g == 0 and prior_g > 0
    post_g, prior_g = grads(0.0)  # only KL(post || sg(prior)): regularises the posterior alone
    assert post_g > 0 and prior_g == 0
    post_g, prior_g = grads(0.8)
    assert prior_g == pytest.approx(4 * post_g)  # 0.8 vs 0.2 of the same gradient magnitude


def test_free_nats_floor_the_batch_mean():
    mean = torch.zeros(2, 3, requires_grad=True)
    state = RSSMState(None, None, mean, torch.ones(2, 3))
    loss, kl = balanced_kl(state, RSSMState(None, None, torch.full((2, 3), 0.1), torch.ones(2, 3)), 0.8, 1.0)
    assert float(kl) < 1.0 and float(loss.detach()) == pytest.approx(1.0)


def test_cem_finds_the_optimum_of_an_analytic_score():
    target = torch.tensor([0.3, -0.5, 0.7, 0.1])

    def score(a):
        return -((a[:, 0] - target) ** 2).sum(-1)

    plan = cem_plan(score, CEMConfig(population=400, iterations=15, mask_pick=False),
                    generator=torch.Generator().manual_seed(0))
    assert torch.allclose(plan[0], target, atol=0.02)
    mask = torch.zeros(64, 64, dtype=torch.bool)
    mask[40:50, 5:15] = True  # the unconstrained optimum's pick (0.3, -0.5) lies off this mask
    plan = cem_plan(score, CEMConfig(population=400, iterations=15), mask, torch.Generator().manual_seed(0))
    assert bool(on_mask(plan[:, :2], mask)[0])
    assert torch.allclose(plan[0, 2:], target[2:], atol=0.05)


def test_cem_stops_once_a_coarse_score_ties_all_elites():
    target = torch.tensor([0.3, -0.5, 0.7, 0.1])

    def coarse(a):  # like a bf16 score: nearby actions get exactly the same value
        return torch.round(-((a[:, 0] - target) ** 2).sum(-1) * 50) / 50

    config = CEMConfig(population=400, iterations=60, mask_pick=False)
    trace: list = []
    plan = cem_plan(coarse, config, generator=torch.Generator().manual_seed(0), trace=trace)
    assert len(trace) < 30  # stopped on the tie, long before the 60 iterations
    assert ((plan[0] - target) ** 2).sum() < 0.02 * 2  # within about one quantum of the optimum
    elite_values = coarse(trace[-1][0][trace[-1][1]])
    assert elite_values.max() == elite_values.min()


def test_fast_horizon_one_scorer_matches_the_plain_rollout(env):
    policy = _policy(head="nc").eval()
    obs, _ = env.reset(seed=1)
    batch = observation_to_lerobot(obs)
    from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images
    from clothflat.policies.planet_clothpick.world_model import to_model_images

    encoded = policy.model.encode(to_model_images(batch_images(batch, ("rgb",))))
    h, _ = policy.model.transition.initial(1, "cpu")
    state = policy.model.transition.posterior(h, encoded.embed[:, 0], sample=False)
    actions = torch.rand(50, 1, 4) * 2 - 1
    fast = policy.scorer(state, encoded)(actions)
    assert fast.shape == (50,)
    rolled = policy.model.transition.imagine(state.h.expand(50, -1), state.z.expand(50, -1), actions, sample=False)
    out = policy.model.head(rolled.features())[:, 0]
    reward_of = policy._reward_function(state)
    assert torch.allclose(fast, reward_of(out, actions[:, 0]), atol=1e-5)
    policy.config.horizon = 2  # the general path adds the second step's reward to the same first step
    two = policy.scorer(state, encoded)(torch.cat([actions, actions], 1))
    assert two.shape == (50,) and not torch.allclose(two, fast)


@pytest.mark.parametrize("mask_source", ["env", "none"])
def test_clothmaskpick_picks_lie_on_the_mask(env, mask_source):
    policy = _policy(mask_source=mask_source).eval()
    on = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        policy.reset()
        action = policy.select_action(observation_to_lerobot(obs))
        assert action.shape == (1, 4) and action.abs().max() <= 1
        on.append(bool(on_mask(action[:, :2], torch.from_numpy(obs["mask"]))[0]))
        if mask_source == "env":
            samples, _ = policy.last_plan_trace[-1]
            assert on_mask(samples[:, 0, :2], torch.from_numpy(obs["mask"])).all()
    if mask_source == "env":
        assert all(on)


def test_save_and_load_give_identical_actions(env, tmp_path):
    policy = _policy(belief="filter").eval()
    policy.save_pretrained(tmp_path / "m")
    loaded = PlaNetClothPickPolicy.from_pretrained(tmp_path / "m").eval()
    assert (tmp_path / "m" / "model.safetensors").exists() and (tmp_path / "m" / "config.json").exists()
    obs, _ = env.reset(seed=2)
    batch = observation_to_lerobot(obs)
    for p in (policy, loaded):
        p.reset()
    for _ in range(2):
        assert torch.equal(policy.select_action(batch), loaded.select_action(batch))


def test_loss_falls_on_a_tiny_dataset(dataset, tmp_path):
    _train_tiny(dataset, tmp_path / "run", "--steps=40", "--batch_size=8", "--log_freq=10", "--save_freq=40")
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert log[-1]["observation"] < 0.7 * log[0]["observation"]
    assert all(np.isfinite(r["loss"]) for r in log)
    for term in ("obs_rgb", "reward", "prior_reward", "kl", "kl_value", "overshooting", "data_wait_s"):
        assert term in log[-1]


def test_resumed_training_matches_an_uninterrupted_run(dataset, tmp_path):
    common = _tiny_flags(dataset, "--batch_size=4", "--log_freq=1", "--save_freq=2")
    train(parse_train_flags([*common, "--steps=4", f"--output_dir={tmp_path / 'a'}"]), progress=False)
    train(parse_train_flags([*common, "--steps=2", f"--output_dir={tmp_path / 'b'}"]), progress=False)
    train(parse_train_flags([*common, "--steps=4", f"--output_dir={tmp_path / 'b'}", "--resume=true"]), progress=False)
    a = PlaNetClothPickPolicy.from_pretrained(tmp_path / "a" / "checkpoints" / "last" / "pretrained_model")
    b = PlaNetClothPickPolicy.from_pretrained(tmp_path / "b" / "checkpoints" / "last" / "pretrained_model")
    for (name, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(pa, pb), name
    with pytest.raises(ValueError, match="resume"):
        train(parse_train_flags([*common, "--steps=4", f"--output_dir={tmp_path / 'a'}"]), progress=False)
    # a resume that would train on other data or another model is refused, naming what changed
    for flag, fragment in ((f"--dataset.root={tmp_path}", "dataset_root="),
                           ("--policy.hidden=48", "policy.hidden=32 -> 48")):
        with pytest.raises(ValueError, match=rf"--resume: .*{fragment}"):
            train(parse_train_flags([*common, "--steps=6", f"--output_dir={tmp_path / 'b'}", "--resume=true", flag]),
                  progress=False)
    assert json.loads((tmp_path / "b" / "checkpoints" / "last" / "training_state" / "training_step.json")
                      .read_text())["step"] == 4  # nothing trained


def test_bad_flags_and_configs_name_the_value():
    with pytest.raises(ValueError, match="--policy.bogus=1"):
        parse_train_flags(["--dataset.root=x", "--policy.bogus=1"])
    with pytest.raises(ValueError, match="--steps=many"):
        parse_train_flags(["--dataset.root=x", "--steps=many"])
    with pytest.raises(ValueError, match="mask_source"):
        PlaNetClothPickConfig(device="cpu", mask_source="sky")
    with pytest.raises(ValueError, match="ir"):
        PlaNetClothPickConfig(device="cpu", outputs="ir")
    with pytest.raises(ValueError, match="head_layers=0"):
        PlaNetClothPickConfig(device="cpu", head_layers=0)


def test_head_layers_set_the_depth_of_the_head():
    deep = _policy(head="nc", head_layers=5).model.head
    assert sum(isinstance(m, torch.nn.Linear) for m in deep) == 5 and deep[-1].out_features == 2
    assert sum(isinstance(m, torch.nn.Linear) for m in _policy().model.head) == 3


def test_stock_lerobot_train_trains_the_plugin(dataset, tmp_path):
    cmd = [os.path.join(os.path.dirname(sys.executable), "lerobot-train"), "--policy.type=planet_clothpick",
           "--policy.discover_packages_path=clothflat.policies", "--dataset.repo_id=clothflat/unit",
           f"--dataset.root={dataset}", "--steps=2", "--batch_size=2", "--policy.device=cpu",
           "--policy.push_to_hub=false", "--wandb.enable=false", f"--output_dir={tmp_path / 'stock'}",
           "--save_freq=2", "--num_workers=0", "--dataset.video_backend=pyav",
           *(f"--policy.{k}={v}" for k, v in TINY.items())]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    saved = tmp_path / "stock" / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((saved / "config.json").read_text())["type"] == "planet_clothpick"
    PlaNetClothPickPolicy.from_pretrained(saved)


def test_cpu_and_cuda_share_one_code_path(dataset):
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device on this machine")
    cache = build_cache(dataset, progress=False)
    batch = cache_batch(cache, 2, 4, np.random.default_rng(0), ("rgb",))
    losses = []
    for device in ("cpu", "cuda"):
        policy = _policy().to(device).eval()
        loss, _ = policy.forward({k: v.to(device) for k, v in batch.items()})
        losses.append(float(loss))
    assert losses[0] == pytest.approx(losses[1], rel=1e-3)


@pytest.mark.parametrize("head", ["reward", "nc"])
def test_diagnostics_compare_against_the_no_change_predictor(dataset, head):
    import pyarrow.parquet as pq

    from clothflat.policies.planet_clothpick.diagnostics import diagnose, format_diagnosis

    policy = _policy(head=head, outputs="rgb+mask", belief="reset")
    d = diagnose(policy, dataset, split="train")
    policy.config.belief = "filter"
    filtered = diagnose(policy, dataset, split="train")
    assert filtered["belief"] == "filter" and filtered["change_mse"] != d["change_mse"]  # other beliefs, same data
    assert filtered["change_mse_no_change"] == d["change_mse_no_change"]
    assert d["episodes"] == 4 and np.isfinite(d["change_mse"]) and 0 <= d["sign_accuracy"] <= 1
    assert d["rgb_posterior_mse"] > 0 and d["mask_prior_mse"] > 0
    table = pq.read_table(next((dataset / "data").rglob("*.parquet")),
                          columns=["observation.nc", "next.reward", "episode_index"]).to_pydict()
    nc = np.ravel(table["observation.nc"])
    reward = np.ravel(table["next.reward"])
    ep = np.array(table["episode_index"])
    steps = [(i, i + 1) for i in range(len(nc) - 1) if ep[i] == ep[i + 1] and ep[i] < 4 and abs(reward[i]) < 0.5 - 1e-6]
    baseline = np.mean([(nc[j] - nc[i]) ** 2 for i, j in steps])
    assert d["non_penalty_steps"] == len(steps)
    assert d["change_mse_no_change"] == pytest.approx(baseline, rel=1e-4)
    assert "beats the no-change predictor" in format_diagnosis(d)


def test_diagnose_command_overrides_the_belief_of_a_checkpoint(dataset, tmp_path):
    from clothflat.cli import main

    ckpt = str(_train_tiny(dataset, tmp_path / "run", "--steps=2", "--batch_size=2", "--policy.outputs=rgb+mask"))
    figures = {}
    for belief in ("reset", "filter"):
        main(["diagnose", ckpt, "--dataset", str(dataset), "--split", "train", "--episodes", "2",
              "--belief", belief, "--out", str(tmp_path / f"{belief}.json")])
        figures[belief] = json.loads((tmp_path / f"{belief}.json").read_text())
        assert figures[belief]["belief"] == belief and figures[belief]["episodes"] == 2
    assert figures["reset"]["change_mse"] != figures["filter"]["change_mse"]
    with pytest.raises(SystemExit):
        main(["diagnose", ckpt, "--dataset", str(dataset), "--belief", "sometimes"])
    assert main(["diagnose", "oracle", "--dataset", str(dataset)]) == 2  # a scripted policy has no world model
    assert main(["diagnose", ckpt, "--dataset", str(dataset), "--episodes", "0"]) == 2


def test_stock_lerobot_eval_runs_a_checkpoint_on_the_registered_env(dataset, tmp_path):
    ckpt = _train_tiny(dataset, tmp_path / "run", "--steps=2", "--batch_size=2")
    cmd = [os.path.join(os.path.dirname(sys.executable), "lerobot-eval"), f"--policy.path={ckpt / 'pretrained_model'}",
           "--env.type=clothflat", "--env.discover_packages_path=clothflat.lerobot_plugins", "--env.episode_length=2",
           "--eval.n_episodes=1", "--eval.batch_size=1", "--policy.device=cpu", f"--output_dir={tmp_path / 'eval'}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "'n_episodes': 1" in run.stdout + run.stderr


def test_time_budget_stops_and_saves(dataset, tmp_path):
    last = _train_tiny(dataset, tmp_path, "--steps=50", "--batch_size=2", "--time_budget_s=0.001")
    step = json.loads((last / "training_state" / "training_step.json").read_text())
    assert step["step"] == 1


def test_later_picks_stay_on_the_masks_given_for_later_steps():
    mask = torch.ones(64, 64, dtype=torch.bool)
    later = torch.zeros(64, 64, dtype=torch.bool)
    later[:32, :32] = True  # step 2 may only pick in the top-left quarter

    def score(a):
        return -((a[:, 1, :2] - torch.tensor([0.8, 0.8])) ** 2).sum(-1)  # wants step 2's pick bottom-right

    trace: list = []
    plan = cem_plan(score, CEMConfig(population=300, iterations=10, horizon=2), mask,
                    torch.Generator().manual_seed(0), trace=trace, later_masks=lambda mean: [later])
    for samples, _ in trace:
        assert on_mask(samples[:, 1, :2], later).all()
    assert plan.shape == (2, 4) and (plan[1, :2] < 0.05).all()


def test_horizon_two_with_a_decoded_mask_plans(env):
    policy = _policy(horizon=2, outputs="rgb+mask").eval()
    obs, _ = env.reset(seed=0)
    action = policy.select_action(observation_to_lerobot(obs))
    assert action.shape == (1, 4) and bool(on_mask(action[:, :2], torch.from_numpy(obs["mask"]))[0])


@pytest.mark.parametrize("native, warned", [(False, True), (True, False), (None, False)])
def test_bf16_autocast_on_a_cpu_without_native_bf16_warns(dataset, tmp_path, monkeypatch, native, warned):
    import warnings

    from clothflat.training import train as train_module

    monkeypatch.setattr(train_module, "native_bf16_cpu", lambda: native)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _train_tiny(dataset, tmp_path, "--steps=1", "--batch_size=2", "--policy.use_amp=true")
    hits = [w for w in caught if "without native bf16" in str(w.message)]
    assert len(hits) == int(warned)
    assert not warned or "--policy.use_amp=false" in str(hits[0].message)


def test_native_bf16_reads_the_cpu_flags(tmp_path):
    from clothflat.training.train import native_bf16_cpu

    cpuinfo = tmp_path / "cpuinfo"
    for text, expected in [("flags : fpu avx512f avx512_bf16\n", True), ("flags : fpu avx512f\n", False),
                           ("flags : fpu amx_bf16 amx_tile\n", True), ("Features : fp asimd bf16\n", True)]:
        cpuinfo.write_text(text)
        assert native_bf16_cpu(cpuinfo) is expected
    assert native_bf16_cpu(tmp_path / "missing") is None


def test_amp_script_takes_an_override_and_refuses_a_bad_one():
    def amp(value):
        return subprocess.run(["bash", "-c", 'source experiments/amp.sh && echo "amp=$amp"'],
                              env={**os.environ, "AMP": value}, capture_output=True, text=True)

    assert [amp(v).stdout.strip() for v in ("true", "false")] == ["amp=true", "amp=false"]
    bad = amp("maybe")
    assert bad.returncode == 2 and "AMP: 'maybe'" in bad.stderr and "amp=" not in bad.stdout


def test_eval_freq_evaluates_the_policy_being_trained_into_the_log(dataset, tmp_path):
    from clothflat.cli import main

    sizes = {**TINY, "population": 20, "iterations": 2}
    assert main(["train", f"--dataset.root={dataset}", f"--output_dir={tmp_path / 'run'}", "--steps=4", "--batch_size=2",
                 "--eval_freq=2", "--eval_episodes=2", *(f"--policy.{k}={v}" for k, v in sizes.items())]) == 0
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    evals = [r for r in log if "eval" in r]
    assert [r["step"] for r in evals] == [2, 4]  # every eval_freq updates, on the first eval states
    for r in evals:
        assert r["eval"]["episodes"] == 2 and 0 < r["eval"]["nc0"] <= 1 and 0 <= r["eval"]["nc@20"] <= 1
    assert evals[0]["eval"]["nc0"] == evals[1]["eval"]["nc0"]  # the same states each time
