"""Multi-step rollout error: each learned model stepped forward from held-out states with the true actions.

For held-out (test) functions, trajectories start from states of the shipped state pool that are not
among the dataset's inputs, and follow uniformly random actions (the training distribution of actions)
for ``rollout_horizon`` steps under the true dynamics. Each model then predicts the same trajectory,
ŝ_{t+1} = ŝ_t + Δ̂(ŝ_t, a_t), from the same start, conditioning on the function's example data as in the
held-out evaluation (the FE on ``eval_examples`` points, the transformer on its ``tf_examples``, the oracle
on the true ratios). The error at horizon t is the mean over state dimensions of ((ŝ_t − s_t) / σ_s)²,
σ_s the per-dimension std of the dataset's states, and its median over functions × starts: a model
whose rollout diverges stays in the median's tail instead of turning a mean into infinity.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from benchmarks import _timing
from benchmarks.sysid.config import ALL_LABELS, ENV_ID, N_OUT, Data, Scale, evaluation_examples
from benchmarks.sysid.models import Model

# Predicted states are clipped here so that a diverging rollout stays finite (its error is then huge).
STATE_LIMIT = 1e6


# Below this many unseen pool states (the dataset drew nearly every pool state: the shipped pool holds
# 10,000 and --scale paper draws 200,000 inputs from it), held-out states are simulated instead.
MIN_HELD_OUT_STATES = 500
WALK_STEPS = 5  # random-action steps of the default dynamics from a pool state to a held-out state


def held_out_pool_states(data: Data) -> np.ndarray:
    """States (P, 17) that are not among the dataset's inputs.

    The shipped pool's states that the dataset did not draw; when fewer than ``MIN_HELD_OUT_STATES``
    are left, the states reached from pool states by ``WALK_STEPS`` uniformly random actions under the
    default dynamics (continuous states: none is a pool state, so none is a dataset input).
    """
    from fe_envs.envs.half_cheetah_hip import load_state_pool

    pool_qpos, pool_qvel = load_state_pool()
    pool = np.concatenate([pool_qpos[:, 1:], pool_qvel], axis=1).astype(np.float32)
    seen = {row.tobytes() for row in data.x[:, :N_OUT].cpu().numpy()}
    unseen = pool[[i for i, row in enumerate(pool) if row.tobytes() not in seen]]
    if len(unseen) >= MIN_HELD_OUT_STATES:
        return unseen
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1.0, 1.0, size=(1, len(pool), WALK_STEPS, 6))
    walked = simulate(np.ones((1, data.task["train"].shape[1])), pool[None].astype(np.float64), actions)
    return walked[0, :, -1].astype(np.float32)


def simulate(tasks: np.ndarray, start: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """True states (F, R, T + 1, 17) from ``start`` (F, R, 17) under ``actions`` (F, R, T, 6), per task."""
    import fe_envs  # noqa: F401  (registers the environments)

    f, r, t = actions.shape[:3]
    env = gym.make(ENV_ID, n_example_points=0).unwrapped
    states = np.empty((f, r, t + 1, N_OUT))
    states[:, :, 0] = start
    for i, task in enumerate(tasks):
        env.set_hidden_params(task)
        for step in range(t):
            x = np.concatenate([states[i, :, step], actions[i, :, step]], axis=1)
            states[i, :, step + 1] = states[i, :, step] + env.simulate_transitions(x)
    env.close()
    return states


def true_trajectories(data: Data, scale: Scale, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """States (F, R, T + 1, 17) and actions (F, R, T, 6) of the first ``rollout_functions`` test functions."""
    rng = np.random.default_rng(seed)
    held_out = held_out_pool_states(data)
    tasks = data.task["test"][: scale.rollout_functions].cpu().numpy().astype(np.float64)
    f, r, t = len(tasks), scale.rollout_starts, scale.rollout_horizon
    actions = rng.uniform(-1.0, 1.0, size=(f, r, t, 6))
    start = np.stack([held_out[rng.choice(len(held_out), size=r, replace=False)] for _ in range(f)])
    return simulate(tasks, start, actions), actions


# The chaos floor: the true dynamics started this far (in state stds) from the true start.
CHAOS_EPSILON = 1e-3


def chaos_floor(data: Data, states: np.ndarray, actions: np.ndarray, state_std: np.ndarray) -> np.ndarray:
    """Rollout error (T,) of the TRUE dynamics started ``CHAOS_EPSILON`` state stds off the true start.

    No model can be expected to beat this by much: it is what an error of 0.1 % of a state std in the
    first state grows to under the simulator itself (contacts make the cheetah's dynamics chaotic).
    """
    rng = np.random.default_rng(1)
    tasks = data.task["test"][: states.shape[0]].cpu().numpy().astype(np.float64)
    start = states[:, :, 0] + CHAOS_EPSILON * state_std * rng.standard_normal(states[:, :, 0].shape)
    perturbed = simulate(tasks, start, actions)
    error = (((perturbed - states) / state_std) ** 2).mean(-1)  # (F, R, T + 1)
    return np.median(error[:, :, 1:].reshape(-1, error.shape[-1] - 1), axis=0)


@torch.no_grad()
def model_rollout(
    model: Model, data: Data, scale: Scale, start: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """Predicted states (F, R, T + 1, 17) from ``start`` (F, R, 17) under ``actions`` (F, R, T, 6)."""
    ex = evaluation_examples(data, scale, model.eval_examples)
    f = start.shape[0]
    ex_x, ex_y = data.x[ex].expand(f, -1, -1), data.y["test"][:f, ex]
    task = data.task["test"][:f]
    states = [start]
    for step in range(actions.shape[2]):
        x = torch.cat([states[-1], actions[:, :, step]], dim=-1)
        delta = torch.cat(
            [
                model.predict(
                    ex_x[c : c + scale.eval_chunk],
                    ex_y[c : c + scale.eval_chunk],
                    x[c : c + scale.eval_chunk],
                    task[c : c + scale.eval_chunk],
                )
                for c in range(0, f, scale.eval_chunk)
            ]
        )
        states.append(torch.nan_to_num(states[-1] + delta, nan=STATE_LIMIT).clamp(-STATE_LIMIT, STATE_LIMIT))
    return torch.stack(states, dim=2)


def rollout_errors(trained: list[list[Model]], data: Data, scale: Scale) -> dict[str, Any]:
    """Rollout error curves of every model of every seed (``trained``: per seed, its models)."""
    states, actions = true_trajectories(data, scale)
    truth = torch.as_tensor(states, dtype=torch.float32, device=data.x.device)
    acts = torch.as_tensor(actions, dtype=torch.float32, device=data.x.device)
    state_std = data.x[:, :N_OUT].std(0, correction=0)
    errors: dict[str, list[list[float]]] = {}
    for models in trained:
        for model in models:
            was_training = model.module.training
            model.module.eval()
            predicted = model_rollout(model, data, scale, truth[:, :, 0], acts)
            model.module.train(was_training)
            error = (((predicted - truth) / state_std) ** 2).mean(-1)  # (F, R, T + 1)
            median = error[:, :, 1:].flatten(0, 1).median(0).values
            errors.setdefault(model.name, []).append([float(v) for v in median])
    at_horizon = {name: [curve[-1] for curve in curves] for name, curves in errors.items()}
    floor = chaos_floor(data, states, actions, state_std.cpu().numpy().astype(np.float64))
    return {
        "horizon": scale.rollout_horizon,
        "functions": int(states.shape[0]),
        "starts": int(states.shape[1]),
        "unit": "mean over the 17 state dims of ((predicted - true state) / state std)^2, median over "
        "functions x starts",
        "models": {
            name: {
                "label": ALL_LABELS[name],
                "error": curves,
                "error_at_horizon_summary": _timing.summary(at_horizon[name]),
            }
            for name, curves in errors.items()
        },
        "chaos_floor": {
            "epsilon_state_std": CHAOS_EPSILON,
            "what": "the true dynamics started epsilon state stds from the true start, same error measure",
            "error": [float(v) for v in floor],
            "at_horizon_to_mlp": float(floor[-1] / np.median(at_horizon["mlp"])),
        },
        "error_at_horizon_to_mlp": {
            name: float(np.median(v) / np.median(at_horizon["mlp"])) for name, v in at_horizon.items()
        },
        # Errors saturate at the spread of the states within tens of steps; earlier horizons still rank.
        "error_to_mlp_at": {
            str(t): {
                name: float(
                    np.median([c[t - 1] for c in curves]) / np.median([c[t - 1] for c in errors["mlp"]])
                )
                for name, curves in errors.items()
            }
            for t in sorted({1, 10, scale.rollout_horizon})
            if t <= scale.rollout_horizon
        },
    }
