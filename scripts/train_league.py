"""Train the runner league of ``fe/TagPO-v0`` and measure how its members differ.

Method (numpy only, single-threaded): every runner is a small MLP ``2 -> H -> H -> 5`` on its own
position, trained by antithetic evolution strategies (OpenAI-ES with centred ranks and Adam). A
runner's fitness is the game reward against a scripted pursuer with the tagger's physics that,
unlike the ego tagger, sees the runner and heads straight for it (so runners learn to evade rather
than merely park), plus a pull towards the runner's own preferred region (one cell of a 4 x 4 grid
over the arena), which is what makes the league members behave differently::

    fitness_i = mean_t [0.1 * |r_t - g_t| - pull_i * |r_t - anchor_i|]

The pull strengths ``pull_i`` form a geometric ladder, shuffled over the runners: the arena, the
grid and the fitness are symmetric under the square's rotations and reflections, and with one
common pull strength the runners came out as rotated or mirrored copies of a few behaviours.

Half of the training games start both players at the centre (the ego setting); the other half
start them at random positions, so that each policy is sensible over the whole arena, where the
environment samples its function data. Runners never see the tagger, so a runner's trajectory
from the centre depends on its policy only; the measurements below use that.

Usage::

    OMP_NUM_THREADS=1 nice -n 10 python scripts/train_league.py

writes ``fe_envs/assets/tag/runners.npz`` and ``fe_envs/assets/tag/league_stats.json`` and prints
the measurements as Markdown for ``fe_envs/assets/tag/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

# One BLAS/OpenMP thread: the machine is shared, and tiny matrices gain nothing from threads.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from fe_envs.envs._tag_league import LAYER_KEYS, RunnerLeague, mlp_actions  # noqa: E402
from fe_envs.envs._tag_physics import (  # noqa: E402
    REWARD_SCALE,
    RUNNER,
    TAGGER,
    WALL,
    action_force,
    distance,
    integrate,
)

GRID = np.array([-0.675, -0.225, 0.225, 0.675])
ANCHORS = np.array([(x, y) for y in GRID for x in GRID])  # league index = 4 * row + column
TEST_IDS = np.array([1, 6, 8, 13, 15])  # a corner, three edge cells and an inner cell
TRAIN_IDS = np.setdiff1d(np.arange(len(ANCHORS)), TEST_IDS)
REPO = Path(__file__).resolve().parents[1]
# The 7 rotations and reflections of the square other than the identity, as 2 x 2 matrices.
SQUARE_SYMMETRIES = np.array(
    [
        [[0, -1], [1, 0]],
        [[-1, 0], [0, -1]],
        [[0, 1], [-1, 0]],
        [[-1, 0], [0, 1]],
        [[1, 0], [0, -1]],
        [[0, 1], [1, 0]],
        [[0, -1], [-1, 0]],
    ],
    dtype=float,
)


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out-dir", type=Path, default=REPO / "fe_envs" / "assets" / "tag")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=300, help="ES updates per runner")
    parser.add_argument("--pairs", type=int, default=24, help="antithetic pairs per update")
    parser.add_argument("--games", type=int, default=16, help="games per fitness evaluation")
    parser.add_argument("--horizon", type=int, default=50, help="steps per training game")
    parser.add_argument("--hidden", type=int, default=32, help="MLP hidden width")
    parser.add_argument("--sigma", type=float, default=0.05, help="ES perturbation scale")
    parser.add_argument("--lr", type=float, default=0.03, help="Adam step size")
    parser.add_argument("--pull-min", type=float, default=0.04, help="weakest pull towards a region")
    parser.add_argument("--pull-max", type=float, default=0.4, help="strongest pull towards a region")
    return parser.parse_args()


def layer_shapes(hidden: int) -> dict[str, tuple[int, int]]:
    return {
        "w1": (2, hidden),
        "b1": (1, hidden),
        "w2": (hidden, hidden),
        "b2": (1, hidden),
        "w3": (hidden, 5),
        "b3": (1, 5),
    }


def unflatten(theta: np.ndarray, hidden: int) -> dict[str, np.ndarray]:
    """Splits flat parameters ``(..., D)`` into MLP arrays with the same leading dimensions."""
    weights, start = {}, 0
    for key, shape in layer_shapes(hidden).items():
        size = shape[0] * shape[1]
        weights[key] = theta[..., start : start + size].reshape(*theta.shape[:-1], *shape)
        start += size
    return weights


def initial_parameters(rng: np.random.Generator, runners: int, hidden: int) -> np.ndarray:
    parts = []
    for key, (fan_in, fan_out) in layer_shapes(hidden).items():
        scale = 0.0 if key.startswith("b") else 1.0 / np.sqrt(fan_in)
        parts.append(rng.normal(0.0, scale, (runners, fan_in * fan_out)))
    return np.concatenate(parts, axis=-1)


def pursuer_action(tagger: np.ndarray, runner: np.ndarray) -> np.ndarray:
    """Full-strength action straight towards the runner (the pursuer sees it; the ego does not)."""
    delta = runner - tagger
    unit = delta / np.maximum(np.linalg.norm(delta, axis=-1, keepdims=True), 1e-9)
    zero = np.zeros(unit.shape[:-1])
    return np.stack(
        [
            zero,
            np.maximum(unit[..., 0], 0),
            np.maximum(-unit[..., 0], 0),
            np.maximum(unit[..., 1], 0),
            np.maximum(-unit[..., 1], 0),
        ],
        axis=-1,
    )


def play(
    weights: dict[str, np.ndarray],
    runner_pos: np.ndarray,
    tagger_pos: np.ndarray,
    horizon: int,
    anchors: np.ndarray,
    pull: np.ndarray,
) -> np.ndarray:
    """Plays runner MLPs against the pursuer; returns the mean per-step fitness, shape ``(...)``.

    Shapes: weights with leading dimensions ``(...)``, start positions ``(..., games, 2)``, anchors
    broadcastable to ``(..., 1, 2)`` and pulls to ``(..., 1)``. Returns the fitness averaged over
    steps and games.
    """
    r_pos, g_pos = runner_pos, tagger_pos
    r_vel, g_vel = np.zeros_like(r_pos), np.zeros_like(g_pos)
    total = np.zeros(r_pos.shape[:-1])
    for _ in range(horizon):
        r_act = mlp_actions(weights, r_pos)
        g_act = pursuer_action(g_pos, r_pos)
        r_pos, r_vel = integrate(r_pos, r_vel, action_force(r_act, RUNNER.accel), RUNNER.max_speed)
        g_pos, g_vel = integrate(g_pos, g_vel, action_force(g_act, TAGGER.accel), TAGGER.max_speed)
        total += REWARD_SCALE * distance(r_pos, g_pos) - pull * distance(r_pos, anchors)
    return total.mean(axis=-1) / horizon


def pull_strengths(args: argparse.Namespace) -> np.ndarray:
    """Each runner's pull towards its region: a geometric ladder in a seeded random order."""
    order = np.random.default_rng([args.seed, 1]).permutation(len(ANCHORS))
    return np.geomspace(args.pull_min, args.pull_max, len(ANCHORS))[order]


def centred_ranks(values: np.ndarray) -> np.ndarray:
    """Ranks along the last axis mapped to ``[-0.5, 0.5]`` (robust to the fitness scale)."""
    ranks = np.argsort(np.argsort(values, axis=-1), axis=-1).astype(np.float64)
    return ranks / (values.shape[-1] - 1) - 0.5


def train(args: argparse.Namespace) -> np.ndarray:
    """Returns the trained flat parameters, shape ``(runners, D)``."""
    rng = np.random.default_rng(args.seed)
    runners = len(ANCHORS)
    theta = initial_parameters(rng, runners, args.hidden)
    m, v = np.zeros_like(theta), np.zeros_like(theta)
    beta1, beta2 = 0.9, 0.999
    anchors = ANCHORS[:, None, None, :]  # (runner, candidate, game, 2)
    pull = pull_strengths(args)[:, None, None]
    half = args.games // 2
    for step in range(1, args.iterations + 1):
        noise = rng.normal(size=(runners, args.pairs, theta.shape[1]))
        candidates = theta[:, None, :] + args.sigma * np.concatenate([noise, -noise], axis=1)
        # Common random starts for every candidate of an update: fitness differences then come
        # from the parameters, not from the luck of the draw.
        starts = np.zeros((2, args.games, 2))
        starts[:, half:] = rng.uniform(-WALL, WALL, (2, args.games - half, 2))
        shape = (runners, 2 * args.pairs, args.games, 2)
        runner_start = np.broadcast_to(starts[0], shape)
        tagger_start = np.broadcast_to(starts[1], shape)
        fitness = play(
            unflatten(candidates, args.hidden),
            runner_start,
            tagger_start,
            args.horizon,
            anchors,
            pull,
        )
        ranks = centred_ranks(fitness)
        weights = ranks[:, : args.pairs] - ranks[:, args.pairs :]
        grad = np.einsum("rp,rpd->rd", weights, noise) / (2 * args.pairs * args.sigma)
        m = beta1 * m + (1 - beta1) * grad
        v = beta2 * v + (1 - beta2) * grad**2
        m_hat, v_hat = m / (1 - beta1**step), v / (1 - beta2**step)
        theta = theta + args.lr * m_hat / (np.sqrt(v_hat) + 1e-8)
        if step % 25 == 0 or step == 1:
            print(f"update {step:4d}: mean fitness {fitness.mean():+.4f}", flush=True)
    return theta


def centre_trajectories(league: RunnerLeague, horizon: int = 50) -> np.ndarray:
    """Each runner's positions after steps ``1..horizon`` from the centre, ``(runner, horizon, 2)``.

    Runners never see the tagger, so this is their trajectory in every ego episode.
    """
    out = np.zeros((league.size, horizon, 2))
    for i in range(league.size):
        pos, vel = np.zeros(2), np.zeros(2)
        for t in range(horizon):
            force = action_force(league.actions(i, pos[None])[0].astype(np.float64), RUNNER.accel)
            pos, vel = integrate(pos, vel, force, RUNNER.max_speed)
            out[i, t] = pos
    return out


def tagger_returns(paths: np.ndarray) -> dict[str, list[float]]:
    """Ego returns over the paths' length for three reference taggers, one per runner.

    ``stay_at_centre`` needs no knowledge of the runner; ``go_to_region`` heads for the runner's
    mean position and hovers there, which needs only the runner's identity (what the function
    encoder is meant to supply); ``pursuer`` sees the runner throughout, which the ego cannot.
    """
    still = -REWARD_SCALE * np.linalg.norm(paths, axis=-1).sum(axis=-1)
    region, chase = [], []
    for path in paths:
        before = np.concatenate([np.zeros((1, 2)), path[:-1]])  # runner position when acting
        for targets, out in (
            (np.broadcast_to(path.mean(axis=0), path.shape), region),
            (before, chase),
        ):
            pos, vel, total = np.zeros(2), np.zeros(2), 0.0
            for target, runner in zip(targets, path, strict=True):
                force = action_force(pursuer_action(pos, target), TAGGER.accel)
                pos, vel = integrate(pos, vel, force, TAGGER.max_speed)
                total -= REWARD_SCALE * float(np.linalg.norm(pos - runner))
            out.append(total)
    return {
        "stay_at_centre": still.round(3).tolist(),
        "go_to_region": np.round(region, 3).tolist(),
        "pursuer": np.round(chase, 3).tolist(),
    }


def orbit_turns(paths: np.ndarray, settle: int = 10) -> np.ndarray:
    """Signed turns of each runner around its anchor after step ``settle`` (+ = anticlockwise)."""
    rel = paths[:, settle:] - ANCHORS[: len(paths), None]
    angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=1)
    return (angle[:, -1] - angle[:, 0]) / (2 * np.pi)


def measure(league: RunnerLeague, seed: int) -> dict:
    paths = centre_trajectories(league)
    states = np.random.default_rng(seed).uniform(-1, 1, (10_000, 2)).astype(np.float32)
    off = ~np.eye(league.size, dtype=bool)
    fields = np.stack([league.actions(i, states) for i in range(league.size)])
    field_gap = np.linalg.norm(fields[:, None] - fields[None], axis=-1).mean(axis=-1)
    path_gap = np.linalg.norm(paths[:, None] - paths[None], axis=-1).mean(axis=-1)
    # The arena, the grid of anchors and the fitness are symmetric under the square's rotations
    # and reflections, so a runner may be a near-copy of a transformed other runner: measure it.
    images = np.einsum("sab,jtb->sjta", SQUARE_SYMMETRIES, paths)
    image_gap = np.linalg.norm(paths[None, :, None] - images[:, None], axis=-1).mean(axis=-1)
    image_gap[:, ~off] = np.inf  # (symmetry, runner, other runner)
    nearest = image_gap.min(axis=0)
    test, train = list(league.test_ids), list(league.train_ids)
    return {
        "mean_position": paths.mean(axis=1).round(3).tolist(),
        "final_position": paths[:, -1].round(3).tolist(),
        "mean_speed": (np.linalg.norm(np.diff(paths, axis=1), axis=-1).mean(axis=1) / 0.1).round(3).tolist(),
        "orbit_turns": orbit_turns(paths).round(2).tolist(),
        "mean_action": fields.mean(axis=1).round(3).tolist(),
        "min_pairwise_path_gap": float(path_gap[off].min()),
        "min_pairwise_action_gap": float(field_gap[off].min()),
        "test_nearest_train_path_gap": path_gap[np.ix_(test, train)].min(axis=1).round(3).tolist(),
        "nearest_symmetric_image": nearest.argmin(axis=1).tolist(),
        "nearest_symmetric_image_gap": nearest.min(axis=1).round(3).tolist(),
        "returns": tagger_returns(paths),
    }


def fmt(values: list[float] | np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in values) + ")"


def markdown(stats: dict, league: RunnerLeague) -> str:
    rows = [
        "| runner | split | anchor | pull | mean position | final position | mean speed | mean action "
        "| turns | return: tagger stays | goes to region | pursues |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i in range(league.size):
        split = "test" if i in league.test_ids else "train"
        rows.append(
            f"| {i} | {split} | {fmt(ANCHORS[i])} | {stats['pull'][i]:.3f} "
            f"| {fmt(stats['mean_position'][i])} "
            f"| {fmt(stats['final_position'][i])} | {stats['mean_speed'][i]:.2f} "
            f"| {fmt(stats['mean_action'][i])} | {stats['orbit_turns'][i]:+.1f} "
            f"| {stats['returns']['stay_at_centre'][i]:.2f} "
            f"| {stats['returns']['go_to_region'][i]:.2f} "
            f"| {stats['returns']['pursuer'][i]:.2f} |"
        )
    return "\n".join(rows)


def main() -> None:
    args = parse_args()
    start = time.perf_counter()
    theta = train(args)
    seconds = time.perf_counter() - start
    weights = {key: value.astype(np.float32) for key, value in unflatten(theta, args.hidden).items()}
    league = RunnerLeague(weights, TRAIN_IDS, TEST_IDS)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        args.out_dir / "runners.npz",
        **{key: weights[key] for key in LAYER_KEYS},
        train_ids=TRAIN_IDS,
        test_ids=TEST_IDS,
        anchors=ANCHORS.astype(np.float32),
        pull=pull_strengths(args).astype(np.float32),
    )
    stats = measure(league, args.seed)
    stats["pull"] = pull_strengths(args).round(4).tolist()
    stats["training_seconds"] = round(seconds, 1)
    stats["arguments"] = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    stats["arguments"]["out_dir"] = "fe_envs/assets/tag"
    with open(args.out_dir / "league_stats.json", "w") as file:
        json.dump(stats, file, indent=1)
    print(f"trained {league.size} runners in {seconds:.1f} s")
    print(markdown(stats, league))
    for key in (
        "min_pairwise_path_gap",
        "min_pairwise_action_gap",
        "test_nearest_train_path_gap",
        "nearest_symmetric_image",
        "nearest_symmetric_image_gap",
    ):
        print(f"{key}: {stats[key]}")


if __name__ == "__main__":
    main()
