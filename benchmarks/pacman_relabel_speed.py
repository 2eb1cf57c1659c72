"""DQN's gradient steps per second on fe/MsPacmanGoal-v1 against the number of relabelled goals K.

Usage:
    python -m benchmarks.pacman_relabel_speed [--quick] [--out PATH]

One update is one gradient step of ``agents/dqn.py``: a replay sample of 128 transitions, the TD loss
over every (transition, goal) pair, backward, gradient clipping and an Adam step; the paper's defaults
(RAM observations, ψ head, the Boltzmann-expectation target, which takes an extra online forward pass,
hidden 256 × 2, the context entering at the 64-wide last layer), with K = 1, 8 and 40 goals drawn from
the 108 training goals per update, and without relabelling (each transition's stored reward and
context: the K = 1 cost without the relabelling arithmetic). The context has the shipped encoder's 32
coefficients; its values do not change the cost, so the goals get random ones. ``transformer K=40``
is ``--context transformer`` at K = 40: each network's transformer (the defaults: d_model 64, 4 heads,
2 layers, 20 outputs) reads the 40 goals' example sets of 196 points (a 14 x 14 grid, the study's),
with gradients through the online one. Candidates are timed interleaved
(``benchmarks._timing.wall_and_cpu``), on one torch thread, medians over repetitions.

It also times acting: env steps per second of the agent's loop on one env (the wrapper stack with the
shipped encoder, a greedy forward pass per step, storing the transition), and from both it estimates
the wall time of one 250k-step seed with the paper's cadence (40 gradient steps per 100 env steps).
"""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from benchmarks import _output, _timing
from fe_envs import rl
from fe_envs.rl.learned_context import ExampleSetTransformer

ROOT = Path(__file__).resolve().parents[1]
GOALS = (1, 8, 40)
CONTEXT_DIM = 32
TRANSFORMER_EXAMPLES = 196


def load_dqn():
    """``agents/dqn.py`` as a module (the agents are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location("dqn", ROOT / "agents" / "dqn.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def filled_buffer(dqn, args, rng: np.random.Generator):
    """A replay buffer of 10,000 transitions: random RAM and contexts, positions at maze goals."""
    space = gym.spaces.Box(0, 255, (128,), np.uint8)
    rb = dqn.ReplayBuffer(10_000, space, CONTEXT_DIM)
    goals = rl.split_goals(args.env_id, {"goal_set": "all"})
    n = rb.size
    ram = rng.integers(0, 256, (n, 128), dtype=np.uint8)
    ctx = rng.standard_normal((n, CONTEXT_DIM)).astype(np.float32)
    position = goals[rng.integers(len(goals), size=n)] + rng.integers(-8, 9, (n, 2))
    rb.add(ram, ctx, np.roll(ram, 1, 0), ctx, rng.integers(0, 5, n), -rng.random(n), rng.random(n) < 0.02,
           position, rng.random(n) < 0.01)  # fmt: skip
    return rb


def updates(dqn, args, relabel, rb, rng, n: int):
    """A closure running ``n`` of dqn.py's gradient steps (``args.context`` transformer: with one)."""
    base_space = gym.spaces.Box(0, 255, (128,), np.uint8)

    def network():
        if args.context != "transformer":
            return dqn.Agent(base_space, CONTEXT_DIM, 5, args)
        net = ExampleSetTransformer.from_args(args, 2, 1)
        return dqn.Agent(base_space, args.transformer_context_dim, 5, args, net)

    q_network, target_network = network(), network()
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=args.learning_rate)
    device = torch.device("cpu")

    def run() -> None:
        for _ in range(n):
            loss, _ = dqn.td_loss(q_network, target_network, rb.sample(args.batch_size, rng, device), relabel,
                                  args, rng)  # fmt: skip
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(q_network.parameters(), args.max_grad_norm)
            optimizer.step()

    return run


def acting_rate(dqn, args, n_steps: int) -> float:
    """Env steps per second of the agent's acting loop on one env: step, greedy forward, store."""
    encoder, _ = dqn.rl.load_run_encoder(args)
    envs, _ = rl.make_run_envs(args, encoder, with_eval=False)
    base_space = envs.envs[0].unwrapped.observation_space
    ctx_dim = envs.single_observation_space.shape[0] - 128
    q_network = dqn.Agent(base_space, ctx_dim, 5, args)
    rb = dqn.ReplayBuffer(n_steps, base_space, ctx_dim)
    act = dqn.greedy(q_network, (128, ctx_dim), torch.device("cpu"))
    obs, _ = envs.reset(seed=0)

    def run() -> None:
        nonlocal obs
        for _ in range(n_steps):
            actions = act(obs)
            next_obs, rewards, terminations, _, infos = envs.step(actions)
            base, ctx = rl.split_obs(obs, 128, ctx_dim)
            position, caught = rl.step_goal_info(infos)
            rb.add(base, ctx, base, ctx, actions, rewards, terminations, position, caught)
            obs = next_obs

    run()  # warm-up
    _, seconds = _timing.timed(run)
    envs.close()
    return n_steps / seconds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="seconds, for tests")
    parser.add_argument("--out", default=str(_output.RESULTS / "pacman_relabel_speed.json"))
    cli = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    dqn = load_dqn()
    args = dqn.Args(obs_type="ram", context="fe", head="psi")
    rng = np.random.default_rng(0)
    rb = filled_buffer(dqn, args, rng)
    goals = rl.split_goals(args.env_id, {"goal_set": "train"})
    contexts = rng.standard_normal((len(goals), CONTEXT_DIM)).astype(np.float32)
    relabel = rl.GoalRelabeller(goals, contexts, 20, torch.device("cpu"))
    examples = (
        rng.uniform(-1, 1, (len(goals), TRANSFORMER_EXAMPLES, 2)),
        -rng.random((len(goals), TRANSFORMER_EXAMPLES, 1)),
    )
    learned = rl.GoalRelabeller(goals, contexts[:, :0], 20, torch.device("cpu"), examples)
    n, repeats = (2, 2) if cli.quick else (20, 7)
    tasks = {"off": updates(dqn, args, None, rb, rng, n)}
    for k in GOALS:
        tasks[f"K={k}"] = updates(dqn, dqn.Args(**{**vars(args), "relabel_goals": k}), relabel, rb, rng, n)
    transformer = dqn.Args(**{**vars(args), "context": "transformer"})
    tasks["transformer K=40"] = updates(dqn, transformer, learned, rb, rng, max(1, n // 10))
    times = _timing.wall_and_cpu(tasks, repeats)
    done = {name: max(1, n // 10) if name.startswith("transformer") else n for name in tasks}
    rates = {
        name: {clock: done[name] / _timing.median(values[name]) for clock, values in times.items()}
        for name in tasks
    }
    acting = acting_rate(dqn, args, 50 if cli.quick else 2_000)

    steps, cycle, per_cycle = 250_000, args.train_frequency, args.gradient_steps
    n_updates = (steps - args.learning_starts) // cycle * per_cycle
    k40, learned40 = rates["K=40"]["wall"], rates["transformer K=40"]["wall"]
    result = {
        "description": __doc__.splitlines()[0],
        "command": _output.command("benchmarks.pacman_relabel_speed"),
        "config": {
            "batch_size": args.batch_size,
            "hidden_size": args.hidden_size,
            "n_layers": args.n_layers,
            "late_size": args.late_size,
            "head": args.head,
            "target": args.target,
            "context_dim": CONTEXT_DIM,
            "torch_threads": 1,
            "updates_per_timing": n,
            "repeats": repeats,
        },  # fmt: skip
        "updates_per_s": {name: rate["wall"] for name, rate in rates.items()},
        "updates_per_cpu_s": {name: rate["cpu"] for name, rate in rates.items()},
        "cost_vs_off": {
            name: ratio * n / done[name]
            for name, ratio in _timing.paired_ratios(times["wall"], "off").items()
        },
        "acting_env_steps_per_s": acting,
        "estimate_250k_seed": {
            "gradient_steps": n_updates,
            "training_s": n_updates / k40,
            "acting_s": steps / acting,
            "total_min": (n_updates / k40 + steps / acting) / 60,
            "transformer_total_min": (n_updates / learned40 + steps / acting) / 60,
            "note": "K = 40, the paper's cadence (40 gradient steps per 100-step cycle after "
            f"{args.learning_starts} steps), RAM; evaluations not included; transformer: "
            "--context transformer, its acting cost taken as the FE's",
        },
        "machine": _output.machine(),
    }
    print({name: round(rate["wall"], 1) for name, rate in rates.items()}, f"acting {acting:.0f} steps/s")
    print(f"one 250k-step seed: about {result['estimate_250k_seed']['total_min']:.0f} min")
    _output.write_json(cli.out, result)


if __name__ == "__main__":
    main()
