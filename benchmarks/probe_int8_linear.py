"""Probe: would int8 matrix products make the shipped planner's per-candidate layers faster on this CPU?

Takes the layers that `OneStepScorer` runs per candidate and view (the action's share of the transition's
first layer, the GRU's input gates, the prior's mean, the NC head) from a checkpoint, and times each on a
pass of CHUNK_ROWS random rows in float32 and as torch's dynamically quantised int8 linear layer (int8
weights per tensor or per output channel, activations quantised per call; fbgemm / oneDNN kernels), CPU time
on one thread, with the largest error relative to the layer's largest float32 output:

    OMP_NUM_THREADS=1 python benchmarks/probe_int8_linear.py [--policy pretrained:cpu-small] [--repeats 200]
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.ao.nn.quantized.dynamic import Linear as DynamicInt8Linear

from clothflat.eval.runner import planet_actor
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import CHUNK_ROWS
from clothflat.table import print_table


def per_candidate_layers(policy: str) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """(name, weight, bias) of each layer the one-step scorer runs per candidate-view, in its order."""
    model = planet_actor(policy, "probe_int8_linear").policy.model
    t = model.transition
    w = t.embed_state_action.weight.detach()
    layers = [("action share of the first layer", w[:, t.z_dim:], torch.zeros(w.shape[0])),
              ("GRU input gates", t.rnn.weight_ih.detach(), t.rnn.bias_ih.detach()),
              ("prior hidden", t.embed_prior.weight.detach(), t.embed_prior.bias.detach()),
              ("prior mean", t.prior_out.weight.detach()[:t.stoch], t.prior_out.bias.detach()[:t.stoch])]
    heads = [m for m in model.head if isinstance(m, torch.nn.Linear)]
    layers += [(f"NC head {i + 1}", m.weight.detach(), m.bias.detach()) for i, m in enumerate(heads)]
    return layers


def int8_layer(weight: torch.Tensor, bias: torch.Tensor, per_channel: bool) -> DynamicInt8Linear:
    """The layer as a dynamically quantised int8 linear layer (symmetric weights)."""
    layer = DynamicInt8Linear(weight.shape[1], weight.shape[0])
    if per_channel:
        scales = (weight.abs().amax(1) / 127).clamp_min(1e-12).double()
        q = torch.quantize_per_channel(weight, scales, torch.zeros(len(scales), dtype=torch.long), 0, torch.qint8)
    else:
        q = torch.quantize_per_tensor(weight, max(weight.abs().max().item() / 127, 1e-12), 0, torch.qint8)
    layer.set_weight_bias(q, bias)
    return layer


def cpu_seconds(fn, x: torch.Tensor, repeats: int) -> float:
    """CPU seconds per call of fn(x), after one warm-up call."""
    fn(x)
    t0 = time.process_time()
    for _ in range(repeats):
        fn(x)
    return (time.process_time() - t0) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="pretrained:cpu-small", help="a checkpoint or pretrained:NAME")
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per layer and kind")
    args = parser.parse_args()
    torch.manual_seed(0)
    rows, totals = [], {"fp32": 0.0, "int8 per tensor": 0.0, "int8 per channel": 0.0}
    with torch.no_grad():
        for name, weight, bias in per_candidate_layers(args.policy):
            x = torch.randn(CHUNK_ROWS, weight.shape[1])
            exact = torch.nn.functional.linear(x, weight, bias)
            kinds = {"fp32": lambda v, w=weight, b=bias: torch.nn.functional.linear(v, w, b),
                     "int8 per tensor": int8_layer(weight, bias, False),
                     "int8 per channel": int8_layer(weight, bias, True)}
            seconds = {k: cpu_seconds(f, x, args.repeats) for k, f in kinds.items()}
            for k, s in seconds.items():
                totals[k] += s
            errors = [float((kinds[k](x) - exact).abs().max() / exact.abs().max()) for k in list(kinds)[1:]]
            rows.append((name, f"{weight.shape[1]} x {weight.shape[0]}", *(f"{s * 1e6:.0f}" for s in seconds.values()),
                         *(f"{e:.3f}" for e in errors)))
    rows.append(("all", "", *(f"{s * 1e6:.0f}" for s in totals.values()), "", ""))
    print(f"torch {torch.__version__}, engine {torch.backends.quantized.engine}, {torch.get_num_threads()} thread(s), "
          f"{CHUNK_ROWS} rows per pass, CPU microseconds per pass; speed-up of all: "
          + ", ".join(f"{k} {totals['fp32'] / s:.2f}x" for k, s in totals.items() if k != "fp32"))
    print_table(["layer", "in x out", "fp32 us", "int8/tensor us", "int8/channel us", "rel. error /tensor",
                 "rel. error /channel"], rows)


if __name__ == "__main__":
    main()
