"""How the runners of a tag league differ: paths, action fields, the square's symmetries, the split.

Used by ``scripts/train_league.py`` (to choose the v1 and v2 splits and write the statistics) and by the tests
(to check the mirror rule on the shipped league). Numpy only.

Two distances between runners, both in arena units:

- path distance: the mean over the 50 steps of the gap between two runners' positions on their path from
  the centre (runners never see the tagger, so that path is the same in every ego episode);
- action distance: the mean over positions of the L2 gap between two runners' action vectors (5,).

The arena, the physics and the pursuer are symmetric under the 8 rotations and reflections of the square,
so a runner can be a near-copy of a transformed other runner. The *image* of runner j under a symmetry S
moves along ``S p_j(t)`` and acts ``P_S a_j(S^T x)`` at x, where ``P_S`` permutes the four push
intensities ``(+x, -x, +y, -y)`` as S permutes those directions. The *symmetric distance* between i and j
is the smallest distance from i to any of j's 8 images (the identity included).
"""

from __future__ import annotations

import numpy as np

from fe_envs.envs.tag_league import RunnerLeague
from fe_envs.envs.tag_physics import REWARD_SCALE, RUNNER, TAGGER, action_force, integrate

# The 8 rotations and reflections of the square as 2 x 2 matrices; the identity first.
SYMMETRIES = np.array(
    [
        [[1, 0], [0, 1]],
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
PUSH_DIRECTIONS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])
"""The direction each action component ``1..4`` pushes (component 0 is the no-op)."""


def action_permutation(symmetry: np.ndarray) -> np.ndarray:
    """Index map ``(5,)``: the image policy's component k is the original's component ``perm[k]``.

    The image pushes along ``d_k`` exactly as hard as the original pushes along ``S^T d_k``.
    """
    perm = [0]
    for direction in PUSH_DIRECTIONS:
        source = symmetry.T @ direction
        perm.append(1 + int(np.flatnonzero((PUSH_DIRECTIONS == source).all(axis=1))[0]))
    return np.array(perm)


def symmetric_grid(side: int) -> np.ndarray:
    """Cell centres of a ``side x side`` grid over ``[-1, 1]^2``, shape ``(side^2, 2)``, float32.

    The grid is closed under the square's symmetries, so a transformed grid is a permutation of it.
    """
    ticks = (np.arange(side) + 0.5) / side * 2 - 1
    xs, ys = np.meshgrid(ticks, ticks, indexing="xy")
    return np.stack([xs.ravel(), ys.ravel()], axis=-1).astype(np.float32)


def grid_permutation(grid: np.ndarray, symmetry: np.ndarray) -> np.ndarray:
    """``idx (G,)`` with ``grid[idx[g]] == S^T grid[g]`` (exactly, for a `symmetric_grid`)."""
    side = int(round(np.sqrt(len(grid))))
    moved = grid.astype(np.float64) @ symmetry  # rows x -> x S = (S^T x)^T
    cells = np.rint((moved + 1) / 2 * side - 0.5).astype(int)
    return cells[:, 1] * side + cells[:, 0]


def centre_paths(league: RunnerLeague, horizon: int = 50) -> np.ndarray:
    """Each runner's positions after steps ``1..horizon`` from the centre, ``(runner, horizon, 2)``."""
    out = np.zeros((league.size, horizon, 2))
    for i in range(league.size):
        pos, vel = np.zeros(2), np.zeros(2)
        for t in range(horizon):
            force = action_force(league.actions(i, pos[None])[0].astype(np.float64), RUNNER.accel)
            pos, vel = integrate(pos, vel, force, RUNNER.max_speed)
            out[i, t] = pos
    return out


def action_fields(league: RunnerLeague, positions: np.ndarray) -> np.ndarray:
    """Every runner's actions at ``positions (G, 2)``: ``(runner, G, 5)``, float32."""
    return np.stack([league.actions(i, positions) for i in range(league.size)])


def path_distances(paths: np.ndarray) -> np.ndarray:
    """Path distance from runner i to the image of runner j under symmetry s: ``(8, R, R)``."""
    images = np.einsum("sab,jtb->sjta", SYMMETRIES, paths)
    return np.linalg.norm(paths[None, :, None] - images[:, None], axis=-1).mean(axis=-1)


def action_distances(fields: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Action distance from runner i to the image of runner j under symmetry s: ``(8, R, R)``.

    ``fields (R, G, 5)`` must be sampled on ``grid``, a `symmetric_grid`.
    """
    runners = len(fields)
    out = np.zeros((len(SYMMETRIES), runners, runners))
    for s, symmetry in enumerate(SYMMETRIES):
        images = fields[:, grid_permutation(grid, symmetry)][..., action_permutation(symmetry)]
        for i in range(runners):
            out[s, i] = np.linalg.norm(fields[i][None] - images, axis=-1).mean(axis=-1)
    return out


def nearest_training_distance(symmetric: np.ndarray, train: np.ndarray) -> np.ndarray:
    """Each training runner's symmetric distance to its nearest other training runner, ``(T,)``.

    ``symmetric (R, R)`` is the min over symmetries of a distance; ``train`` holds league indices.
    """
    block = symmetric[np.ix_(train, train)].copy()
    np.fill_diagonal(block, np.inf)  # a runner's own images are not "another training runner"
    return block.min(axis=1)


def mirror_rule(by_symmetry: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict:
    """The issue's mirror rule for one distance: the figures and whether it holds.

    No held-out runner may be closer to a training runner, or to any of its images, than the median
    over training runners of the distance to their nearest other training runner (images included).
    """
    symmetric = by_symmetry.min(axis=0)
    threshold = float(np.median(nearest_training_distance(symmetric, train)))
    nearest = symmetric[np.ix_(test, train)].min(axis=1)
    plain = by_symmetry[0][np.ix_(test, train)].min(axis=1)
    return {
        "threshold_median_nearest_training": round(threshold, 4),
        "min_test_to_training_image": round(float(nearest.min()), 4),
        "test_to_nearest_training_image": nearest.round(4).tolist(),
        "test_to_nearest_training_no_symmetry": plain.round(4).tolist(),
        "holds": bool(nearest.min() >= threshold),
    }


def choose_training(
    distances: list[np.ndarray], candidates: np.ndarray, test: np.ndarray, minimum: int
) -> np.ndarray:
    """Drops training candidates until the mirror rule holds for every distance; returns the kept ones.

    Args:
        distances: ``(8, R, R)`` arrays, one per measure (path, action).
        candidates: league indices of the training candidates, ``(C,)``.
        test: league indices of the held-out runners.
        minimum: the fewest training runners acceptable.

    One candidate at a time, the one closest to a held-out runner relative to the current threshold is
    dropped, and the thresholds are recomputed (dropping a runner can only raise them). Deterministic.

    Raises:
        RuntimeError: if the rule needs fewer than ``minimum`` training runners.
    """
    symmetric = [d.min(axis=0) for d in distances]
    kept = np.array(candidates)
    while True:
        worst_ratio, worst = np.inf, -1
        for sym in symmetric:
            threshold = np.median(nearest_training_distance(sym, kept))
            ratio = sym[np.ix_(test, kept)].min(axis=0) / threshold  # (kept,)
            j = int(ratio.argmin())
            if ratio[j] < min(worst_ratio, 1.0):
                worst_ratio, worst = ratio[j], j
        if worst < 0:
            return kept
        kept = np.delete(kept, worst)
        if len(kept) < minimum:
            raise RuntimeError(
                f"the mirror rule left fewer than {minimum} training runners; train more candidates "
                f"(--train-candidates) or widen the holes around the held-out runners (--hole)"
            )


def orbit_turns(paths: np.ndarray, anchors: np.ndarray, settle: int = 10) -> np.ndarray:
    """Signed turns of each runner around its anchor after step ``settle`` (+ = anticlockwise)."""
    rel = paths[:, settle:] - anchors[:, None]
    angle = np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=1)
    return (angle[:, -1] - angle[:, 0]) / (2 * np.pi)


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


# --- the statistics of leagues v1 and v2 (fe_envs/assets/tag/README.md) ----------------------


def league_splits(league: RunnerLeague) -> dict[str, np.ndarray]:
    """Split name -> league indices: train, validation (where the league has one), test."""
    named = {"train": league.train_ids, "validation": league.validation_ids, "test": league.test_ids}
    return {name: np.array(ids) for name, ids in named.items() if ids}


def split_summary(values: np.ndarray, splits: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Mean, min and max of a per-runner figure over each split."""
    return {
        name: {"mean": round(float(values[ids].mean()), 3), "min": round(float(values[ids].min()), 3),
               "max": round(float(values[ids].max()), 3)}
        for name, ids in splits.items()
    }  # fmt: skip


def distance_summary(plain: np.ndarray, train: np.ndarray, test: np.ndarray) -> dict[str, float]:
    """Pairwise figures of one distance (no symmetry) ``(R, R)``."""
    off = ~np.eye(len(plain), dtype=bool)
    block = plain[np.ix_(train, train)][~np.eye(len(train), dtype=bool)]
    return {
        "min_any_pair": round(float(plain[off].min()), 4),
        "median_any_pair": round(float(np.median(plain[off])), 4),
        "median_training_pair": round(float(np.median(block)), 4),
        "min_test_to_training": round(float(plain[np.ix_(test, train)].min()), 4),
    }


def orbit_league_stats(
    league: RunnerLeague, anchors: np.ndarray, design: dict, order: np.ndarray, distances: list[np.ndarray]
) -> dict:
    """v1's and v2's statistics: per-runner lists (league order) and the summaries of the assets README.

    Where the league has validation runners the mirror rule is checked for them too
    (``mirror_rule_validation``): no training runner is near one, so validation returns say what held-out
    returns will.
    """
    splits = league_splits(league)
    train, test = splits["train"], splits["test"]
    paths = centre_paths(league)
    speed = np.linalg.norm(np.diff(paths, axis=1), axis=-1).mean(axis=1) / 0.1
    returns = tagger_returns(paths)
    names = ("path", "action")
    rules = {}
    if "validation" in splits:
        rules["mirror_rule_validation"] = {
            name: mirror_rule(d, train, splits["validation"])
            for name, d in zip(names, distances, strict=True)
        }
    return {
        "mirror_rule": {name: mirror_rule(d, train, test) for name, d in zip(names, distances, strict=True)},
        **rules,
        "distances": {
            name: distance_summary(d[0], train, test) for name, d in zip(names, distances, strict=True)
        },
        "speed": split_summary(speed, splits),
        "returns_summary": {k: split_summary(np.array(v), splits) for k, v in returns.items()},
        "per_runner": {
            "anchor": anchors.round(3).tolist(),
            "pull": design["pull"][order].round(4).tolist(),
            "spin": design["spin"][order].round(4).tolist(),
            "mean_position": paths.mean(axis=1).round(3).tolist(),
            "final_position": paths[:, -1].round(3).tolist(),
            "mean_speed": speed.round(3).tolist(),
            "orbit_turns": orbit_turns(paths, anchors).round(2).tolist(),
            "returns": returns,
        },
    }


def orbit_league_markdown(stats: dict) -> str:
    """The summary tables of league v1 or v2 for fe_envs/assets/tag/README.md."""
    splits = list(stats["speed"])  # train, (validation,) test
    titles = {"train": "training runners", "validation": "validation runners", "test": "held-out runners"}

    def row(label: str, figures: dict[str, dict[str, float]]) -> str:
        cells = [
            f"{figures[s]['mean']:.3f} ({figures[s]['min']:.3f} to {figures[s]['max']:.3f})" for s in splits
        ]
        return f"| {label} | " + " | ".join(cells) + " |"

    lines = ["| per runner: mean (min to max) | " + " | ".join(titles[s] for s in splits) + " |"]
    lines.append("|---|" + "---|" * len(splits))
    lines.append(row("mean speed on the path from the centre (max 1.1)", stats["speed"]))
    for key, label in (
        ("stay_at_centre", "return: tagger stays at the centre"),
        ("go_to_region", "return: tagger goes to the runner's region"),
        ("pursuer", "return: the seeing pursuer"),
    ):
        lines.append(row(label, stats["returns_summary"][key]))
    lines += ["", "| distance | path | action |", "|---|---|---|"]
    dist, rule = stats["distances"], stats["mirror_rule"]
    for key, label in (
        ("min_any_pair", "smallest, any two runners"),
        ("median_any_pair", "median, any two runners"),
        ("median_training_pair", "median, two training runners"),
        ("min_test_to_training", "smallest, held-out to training runner"),
    ):
        lines.append(f"| {label} | {dist['path'][key]:.3f} | {dist['action'][key]:.3f} |")
    for key, label in (
        (
            "threshold_median_nearest_training",
            "mirror rule threshold: median over training runners of the distance to the nearest "
            "other training runner or its image",
        ),
        (
            "min_test_to_training_image",
            "smallest distance from a held-out runner to a training runner or its image",
        ),
    ):
        lines.append(f"| {label} | {rule['path'][key]:.4f} | {rule['action'][key]:.4f} |")
    lines.append(f"| rule holds | {rule['path']['holds']} | {rule['action']['holds']} |")
    if "mirror_rule_validation" in stats:
        rule = stats["mirror_rule_validation"]
        key = "min_test_to_training_image"
        lines.append(
            "| smallest distance from a validation runner to a training runner or its image "
            f"| {rule['path'][key]:.4f} | {rule['action'][key]:.4f} |"
        )
        lines.append(f"| rule holds for validation | {rule['path']['holds']} | {rule['action']['holds']} |")
    return "\n".join(lines)
