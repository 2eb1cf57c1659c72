"""What each tag context costs per agent step, at the paper's example counts and at the studies' 200.

Side by side, interleaved, on ``fe/TagPO-v1`` (50-step episodes; one reset every 50 steps):

- ``env_step``: one env step without examples, the unit everything else is measured against;
- ``fe_<N>_<inputs>``: a ``FunctionEncodingWrapper`` reset (the env's reset with N examples, then their
  coefficients in the shipped 256-function encoder), N = 200 or 10,000 (the paper gave its encoder
  5,000-10,000), at ``uniform`` inputs (new every reset) or ``fixed`` ones (the env's
  ``example_inputs="fixed"``; the wrapper then keeps the basis there, ``fe_envs.encoder.fixed_inputs``);
- ``transformer_<N>_act`` / ``_train``: the agents' example-set transformer (``--context transformer``
  defaults: width 64, 2 layers, 4 heads, 20 outputs) on one set of N examples: a forward pass without
  gradients (what acting costs, once per episode) and a forward and backward pass (what each episode of
  a minibatch costs in an update; ``ppo_transformer.py --episode-minibatches`` encodes each episode once).

Each figure is the median over rounds of one call's CPU-and-wall time (one thread, as the agents run);
``per_agent_step_us`` spreads a reset's cost over the episode's 50 steps, on top of one env step. The
transformer's training cost is per episode and update epoch, so an agent pays it ``update_epochs`` times
per episode of data; the JSON lists it per call, and the ratio to the FE's per-episode cost.

Usage::

    python -m benchmarks.tag_context_cost [--rounds 7] [--out PATH]

``--out`` defaults to ``benchmarks/results/tag_context_cost.json``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import fe_envs  # noqa: F401  (registers fe/TagPO-v1)
from benchmarks import _output, _timing
from fe_envs.rl.learned_context import ExampleSetTransformer, TransformerArgs
from fe_envs.wrappers import FunctionEncodingWrapper
from fe_envs.wrappers.pretrained import load_pretrained

ENV_ID = "fe/TagPO-v1"
EPISODE = 50
EXAMPLES = (200, 10_000)
TRANSFORMER_EXAMPLES = (200, 1_000, 10_000)
DEFAULT_OUT = _output.RESULTS / "tag_context_cost.json"


def _env_step() -> Callable[[], object]:
    env = gym.make(ENV_ID, n_example_points=0)
    env.reset(seed=0)
    action = np.full(5, 0.5, np.float32)

    def step() -> None:
        if env.step(action)[3]:
            env.reset()

    return step


def _fe_reset(n: int, inputs: str, encoder: torch.nn.Module) -> Callable[[], object]:
    env = FunctionEncodingWrapper(gym.make(ENV_ID, n_example_points=n, example_inputs=inputs), encoder)
    seeds = iter(range(10**9))
    env.reset(seed=next(seeds))  # at fixed inputs the first reset computes the basis there (untimed)
    return lambda: env.reset(seed=next(seeds))


def _transformer(n: int, train: bool) -> Callable[[], object]:
    torch.manual_seed(0)
    net = ExampleSetTransformer.from_args(TransformerArgs(), 2, 5)
    _, info = gym.make(ENV_ID, n_example_points=n).reset(seed=0)
    x = torch.as_tensor(info["function_data"]["x"])[None]
    y = torch.as_tensor(info["function_data"]["y"])[None]

    def call() -> None:
        if train:
            net.zero_grad()
            net(x, y).sum().backward()
        else:
            with torch.no_grad():
                net(x, y)

    return call


def run(rounds: int = 7) -> dict:
    """Every candidate once per round, ``rounds`` rounds; medians of wall and CPU seconds per call."""
    torch.set_num_threads(1)  # the agents run one thread per process
    encoder = load_pretrained(ENV_ID)
    tasks: dict[str, Callable[[], object]] = {"env_step": _env_step()}
    for n in EXAMPLES:
        for inputs in ("uniform", "fixed"):
            tasks[f"fe_{n}_{inputs}"] = _fe_reset(n, inputs, encoder)
    for n in TRANSFORMER_EXAMPLES:
        tasks[f"transformer_{n}_act"] = _transformer(n, train=False)
        tasks[f"transformer_{n}_train"] = _transformer(n, train=True)
    times = _timing.wall_and_cpu(tasks, rounds)
    step_s = _timing.median(times["cpu"]["env_step"])
    results = {}
    for name in tasks:
        cpu, wall = _timing.median(times["cpu"][name]), _timing.median(times["wall"][name])
        entry = {"cpu_s": cpu, "wall_s": wall, "cpu_rounds": [round(t, 6) for t in times["cpu"][name]]}
        if name.startswith("fe_") or name.endswith("_act"):
            # Once per episode: spread over its steps, on top of the step itself.
            entry["per_agent_step_us"] = 1e6 * (step_s + cpu / EPISODE)
            entry["per_agent_step_over_env_step"] = (step_s + cpu / EPISODE) / step_s
        results[name] = entry
    ratios = _timing.paired_ratios(times["cpu"], "fe_10000_fixed")
    return {
        "env_id": ENV_ID,
        "episode_steps": EPISODE,
        "results": results,
        "cpu_over_fe_10000_fixed": ratios,
        "fixed_speedup_10000": _timing.paired_ratios(
            {k: times["cpu"][k] for k in ("fe_10000_uniform", "fe_10000_fixed")}, "fe_10000_fixed"
        )["fe_10000_uniform"],
        "rounds": rounds,
        "torch_threads": 1,
        "machine": _output.machine(),
        "command": _output.command("benchmarks.tag_context_cost"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the JSON")
    args = parser.parse_args()
    report = run(args.rounds)
    for name, entry in report["results"].items():
        per_step = entry.get("per_agent_step_us")
        extra = "" if per_step is None else f"  {per_step:9.0f} us per agent step"
        print(f"{name:26s} {1e3 * entry['cpu_s']:9.2f} ms CPU a call{extra}")
    print(f"10,000 examples, uniform / fixed inputs: {report['fixed_speedup_10000']:.1f}x")
    _output.write_json(str(args.out), report)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
