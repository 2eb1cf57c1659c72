"""Train the runner leagues of ``fe/TagPO-v0``, ``-v1`` and ``-v2`` and measure how their members differ.

Method (numpy only, single-threaded): every runner is a small MLP ``2 -> H -> H -> 5`` on its own
position, trained by antithetic evolution strategies (OpenAI-ES with centred ranks and Adam). A
runner's fitness is the game reward against a scripted pursuer with the tagger's physics that,
unlike the ego tagger, sees the runner and heads straight for it (so runners learn to evade rather
than merely park), plus a pull towards the runner's own preferred region and, in v1, a reward for
circling that region in the runner's own sense, which is what makes the league members differ::

    fitness_i = mean_t [0.1 * |r_t - g_t| - pull_i * |r_t - anchor_i| + spin_i * w_t(anchor_i)]

where ``w_t`` is the runner's speed around its anchor (+ = anticlockwise; v0 has ``spin_i = 0``).

- v0 (16 runners): anchors at the cells of a 4 x 4 grid, pulls on a geometric ladder in a seeded
  order, a fixed split (league 1, 6, 8, 13, 15 held out).
- v1: anchors anywhere in ``[-0.8, 0.8]^2``, log-uniform pulls, uniform spins. The held-out runners are
  whole orbits of the square's 8 symmetries (3 orbits of 8 at three radii); the training candidates
  are drawn away from them, trained, and then dropped one by one until the mirror rule holds (no
  held-out runner closer to a training runner or to its rotated or mirrored image, in path distance
  and in action distance, than the median distance from a training runner to its nearest other
  training runner, images included); see ``scripts/league_measures.py``.
- v2: v1's design with six held-out orbits (v1's three and three that cross ring and pull) and two
  validation orbits between the rings, for choices made without the held-out runners. The training
  candidates are drawn away from both sets and dropped until the mirror rule holds for both.

Half of the training games start both players at the centre (the ego setting); the other half
start them at random positions, so that each policy is sensible over the whole arena, where the
environment samples its function data.

Usage::

    OMP_NUM_THREADS=1 nice -n 10 python scripts/train_league.py                 # v0
    OMP_NUM_THREADS=1 nice -n 10 python scripts/train_league.py --version v1    # v1
    OMP_NUM_THREADS=1 nice -n 10 python scripts/train_league.py --version v2    # v2

writes ``runners.npz`` + ``league_stats.json`` (v0), ``runners_v1.npz`` + ``league_stats_v1.json``
(v1) or ``runners_v2.npz`` + ``league_stats_v2.json`` (v2) into ``fe_envs/assets/tag`` (``--out-dir``)
and prints the measurements as Markdown for ``fe_envs/assets/tag/README.md``. The ``.npz`` files are
written with fixed zip timestamps, so two runs with the same arguments write the same bytes.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import time
import zipfile
from pathlib import Path

# One BLAS/OpenMP thread: the machine is shared, and tiny matrices gain nothing from threads.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import league_measures as lm  # noqa: E402

from fe_envs.atomic import atomic_paths  # noqa: E402
from fe_envs.envs.tag_league import LAYER_KEYS, RunnerLeague, mlp_actions  # noqa: E402
from fe_envs.envs.tag_physics import (  # noqa: E402
    REWARD_SCALE,
    RUNNER,
    TAGGER,
    WALL,
    action_force,
    distance,
    integrate,
)

GRID = np.array([-0.675, -0.225, 0.225, 0.675])
V0_ANCHORS = np.array([(x, y) for y in GRID for x in GRID])  # league index = 4 * row + column
V0_TEST_IDS = np.array([1, 6, 8, 13, 15])  # a corner, three edge cells and an inner cell
V0_TRAIN_IDS = np.setdiff1d(np.arange(len(V0_ANCHORS)), V0_TEST_IDS)
# v1's held-out orbits: (radius, pull, spin) of the orbit's first member, at 22.5 degrees, so that each
# orbit's 8 anchors lie evenly round a circle. Inner: weak pull (roams); middle: strong (tight loops);
# outer: medium.
V1_TEST_ORBITS = ((0.25, 0.06, 0.03), (0.5, 0.3, -0.02), (0.75, 0.13, 0.01))
# v2's held-out orbits: v1's three, then an inner ring of loopers, a middle ring of roamers and an outer
# ring of tight loopers, each turning the other way from v1's on its ring: six archetypes. Its validation
# orbits lie between the rings at medium pulls, at least 0.15 in design distance (`parameter_gap`) from
# every held-out runner.
V2_TEST_ORBITS = V1_TEST_ORBITS + ((0.25, 0.25, -0.02), (0.5, 0.07, 0.02), (0.75, 0.3, -0.03))
V2_VALIDATION_ORBITS = ((0.375, 0.1, -0.03), (0.625, 0.2, 0.02))
REPO = Path(__file__).resolve().parents[1]
PRESETS = {
    "v0": {"iterations": 300, "files": ("runners.npz", "league_stats.json")},
    "v1": {
        "iterations": 120,
        "files": ("runners_v1.npz", "league_stats_v1.json"),
        "test_orbits": V1_TEST_ORBITS,
        "validation_orbits": (),
        "train_candidates": 136,
    },
    "v2": {
        "iterations": 120,
        "files": ("runners_v2.npz", "league_stats_v2.json"),
        "test_orbits": V2_TEST_ORBITS,
        "validation_orbits": V2_VALIDATION_ORBITS,
        "train_candidates": 200,
    },
}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--version", choices=sorted(PRESETS), default="v0", help="which league")
    parser.add_argument("--out-dir", type=Path, default=REPO / "fe_envs" / "assets" / "tag")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=None, help="ES updates (v0 300, v1 120)")
    parser.add_argument("--pairs", type=int, default=24, help="antithetic pairs per update")
    parser.add_argument("--games", type=int, default=16, help="games per fitness evaluation")
    parser.add_argument("--horizon", type=int, default=50, help="steps per training game")
    parser.add_argument("--hidden", type=int, default=32, help="MLP hidden width")
    parser.add_argument("--sigma", type=float, default=0.05, help="ES perturbation scale")
    parser.add_argument("--lr", type=float, default=0.03, help="Adam step size")
    parser.add_argument("--pull-min", type=float, default=0.04, help="weakest pull towards a region")
    parser.add_argument("--pull-max", type=float, default=0.4, help="strongest pull towards a region")
    v1 = parser.add_argument_group("v1 and v2 only")
    v1.add_argument("--train-candidates", type=int, help="training runners trained (v1 136, v2 200)")
    v1.add_argument("--min-train", type=int, default=96, help="fewest training runners accepted")
    v1.add_argument("--test-orbits", type=int, help="held-out orbits of 8 (v1 1 to 3, v2 1 to 6; all)")
    v1.add_argument("--validation-orbits", type=int, help="validation orbits of 8 (v2 0 to 2; all)")
    v1.add_argument("--spin-max", type=float, default=0.04, help="largest |spin| of a candidate")
    v1.add_argument("--anchor-max", type=float, default=0.8, help="anchors lie in [-a, a]^2")
    v1.add_argument("--hole", type=float, default=0.15, help="parameter gap kept round held-out runners")
    v1.add_argument("--grid", type=int, default=64, help="side of the action-distance grid")
    v1.add_argument("--candidates-cache", type=Path, default=None, help="trained candidates (.npz)")
    args = parser.parse_args(argv)
    preset = PRESETS[args.version]
    if args.iterations is None:
        args.iterations = preset["iterations"]
    if args.version == "v0":
        return args
    if args.train_candidates is None:
        args.train_candidates = preset["train_candidates"]
    for name, low in (("test_orbits", 1), ("validation_orbits", 0)):
        most = len(preset[name])
        if getattr(args, name) is None:
            setattr(args, name, most)
        if not low <= getattr(args, name) <= most:
            flag = "--" + name.replace("_", "-")
            parser.error(f"{flag} must be in {low}..{most} for {args.version}, got {getattr(args, name)}")
    return args


# --- the league's design: anchors, pulls, spins and the split -------------------------------------


def v0_pulls(args: argparse.Namespace) -> np.ndarray:
    """Each v0 runner's pull towards its region: a geometric ladder in a seeded random order."""
    order = np.random.default_rng([args.seed, 1]).permutation(len(V0_ANCHORS))
    return np.geomspace(args.pull_min, args.pull_max, len(V0_ANCHORS))[order]


def orbit_design(orbits: tuple[tuple[float, float, float], ...]) -> np.ndarray:
    """Designs ``(8 k, 4)`` = (anchor x, anchor y, ln pull, spin) of whole orbits, each given as the
    (radius, pull, spin) of its member at 22.5 degrees.

    A reflection reverses the sense of turning, so the reflected members have the opposite spin.
    """
    anchors, pulls, spins = [], [], []
    for radius, pull, spin in orbits:
        first = radius * np.array([np.cos(np.pi / 8), np.sin(np.pi / 8)])
        for symmetry in lm.SYMMETRIES:
            anchors.append(symmetry @ first)
            pulls.append(pull)
            spins.append(spin * np.linalg.det(symmetry))
    return (
        np.column_stack([np.reshape(anchors, (-1, 2)), np.log(pulls), spins]) if anchors else np.zeros((0, 4))
    )


def parameter_gap(a: np.ndarray, b: np.ndarray, spin_max: float) -> np.ndarray:
    """Distance between runner designs ``(..., 4)`` = (anchor x, anchor y, ln pull, spin), ``(...)``.

    A rough proxy of how differently two designs behave, used only to keep candidates away from the
    held-out runners before training; the mirror rule itself is checked on behaviour.
    """
    scale = np.array([1.0, 1.0, 0.25, 0.1 / spin_max])
    return np.linalg.norm((a - b) * scale, axis=-1)


def orbit_league_design(args: argparse.Namespace) -> dict[str, np.ndarray]:
    """v1's and v2's candidates: the held-out orbits first, then the validation orbits (v2), then training
    candidates drawn away from both."""
    preset = PRESETS[args.version]
    test = orbit_design(preset["test_orbits"][: args.test_orbits])
    validation = orbit_design(preset["validation_orbits"][: args.validation_orbits])
    fixed = np.vstack([test, validation])
    rng = np.random.default_rng([args.seed, 2])
    chosen: list[np.ndarray] = []
    low = [-args.anchor_max, -args.anchor_max, np.log(args.pull_min), -args.spin_max]
    high = [args.anchor_max, args.anchor_max, np.log(args.pull_max), args.spin_max]
    while len(chosen) < args.train_candidates:
        draw = rng.uniform(low, high)
        if parameter_gap(fixed, draw, args.spin_max).min() >= args.hole:
            chosen.append(draw)
    design = np.vstack([fixed, np.array(chosen)])
    n_test, n_fixed = len(test), len(fixed)
    return {
        "anchors": design[:, :2],
        "pull": np.exp(design[:, 2]),
        "spin": design[:, 3],
        "test_candidates": np.arange(n_test),
        "validation_candidates": np.arange(n_test, n_fixed),
        "train_candidates": np.arange(n_fixed, len(design)),
    }


# --- evolution strategies --------------------------------------------------------------------------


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


def play(
    weights: dict[str, np.ndarray],
    runner_pos: np.ndarray,
    tagger_pos: np.ndarray,
    horizon: int,
    anchors: np.ndarray,
    pull: np.ndarray,
    spin: np.ndarray | None = None,
) -> np.ndarray:
    """Plays runner MLPs against the pursuer; returns the mean per-step fitness, shape ``(...)``.

    Shapes: weights with leading dimensions ``(...)``, start positions ``(..., games, 2)``, anchors
    broadcastable to ``(..., 1, 2)`` and pulls and spins to ``(..., 1)``. Returns the fitness
    averaged over steps and games. ``spin=None`` (v0) leaves the turning term out altogether, so
    v0's arithmetic is exactly what it always was.
    """
    r_pos, g_pos = runner_pos, tagger_pos
    r_vel, g_vel = np.zeros_like(r_pos), np.zeros_like(g_pos)
    total = np.zeros(r_pos.shape[:-1])
    for _ in range(horizon):
        r_act = mlp_actions(weights, r_pos)
        g_act = lm.pursuer_action(g_pos, r_pos)
        r_pos, r_vel = integrate(r_pos, r_vel, action_force(r_act, RUNNER.accel), RUNNER.max_speed)
        g_pos, g_vel = integrate(g_pos, g_vel, action_force(g_act, TAGGER.accel), TAGGER.max_speed)
        total += REWARD_SCALE * distance(r_pos, g_pos) - pull * distance(r_pos, anchors)
        if spin is not None:
            # Speed around the anchor: the velocity across the anchor's radius (+ = anticlockwise).
            rel = r_pos - anchors
            across = rel[..., 0] * r_vel[..., 1] - rel[..., 1] * r_vel[..., 0]
            total += spin * across / np.maximum(np.linalg.norm(rel, axis=-1), 0.05)
    return total.mean(axis=-1) / horizon


def centred_ranks(values: np.ndarray) -> np.ndarray:
    """Ranks along the last axis mapped to ``[-0.5, 0.5]`` (robust to the fitness scale)."""
    ranks = np.argsort(np.argsort(values, axis=-1), axis=-1).astype(np.float64)
    return ranks / (values.shape[-1] - 1) - 0.5


def train(
    args: argparse.Namespace, anchors: np.ndarray, pulls: np.ndarray, spins: np.ndarray | None
) -> np.ndarray:
    """Trains one runner per anchor ``(R, 2)`` (pulls and spins ``(R,)``); flat parameters ``(R, D)``."""
    rng = np.random.default_rng(args.seed)
    runners = len(anchors)
    theta = initial_parameters(rng, runners, args.hidden)
    m, v = np.zeros_like(theta), np.zeros_like(theta)
    beta1, beta2 = 0.9, 0.999
    anchor = anchors[:, None, None, :]  # (runner, candidate, game, 2)
    pull = pulls[:, None, None]
    spin = None if spins is None else spins[:, None, None]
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
            anchor,
            pull,
            spin,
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


def to_weights(theta: np.ndarray, hidden: int) -> dict[str, np.ndarray]:
    return {key: value.astype(np.float32) for key, value in unflatten(theta, hidden).items()}


# --- writing ---------------------------------------------------------------------------------------


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez_compressed`` with a fixed timestamp on every member, so equal arrays give equal bytes."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key, value in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, buffer.getvalue())


def write(args: argparse.Namespace, arrays: dict[str, np.ndarray], stats: dict) -> None:
    """The league and its measurements, written together and atomically: an interrupted write leaves the
    previous pair (fe_envs.atomic)."""
    npz_name, stats_name = PRESETS[args.version]["files"]
    args.out_dir.mkdir(parents=True, exist_ok=True)
    stats["arguments"] = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    stats["arguments"]["out_dir"] = "fe_envs/assets/tag"
    stats["arguments"].pop("candidates_cache", None)  # a scratch file, not an input of the result
    with atomic_paths(args.out_dir / npz_name, args.out_dir / stats_name) as (npz_tmp, stats_tmp):
        save_npz(npz_tmp, arrays)
        with open(stats_tmp, "w") as file:
            json.dump(stats, file, indent=1)
            file.write("\n")


# --- the two versions ------------------------------------------------------------------------------


def measure(league: RunnerLeague, anchors: np.ndarray, seed: int) -> dict:
    """v0's per-runner measurements (see fe_envs/assets/tag/README.md); v1 adds its own on top."""
    paths = lm.centre_paths(league)
    states = np.random.default_rng(seed).uniform(-1, 1, (10_000, 2)).astype(np.float32)
    off = ~np.eye(league.size, dtype=bool)
    fields = lm.action_fields(league, states)
    field_gap = np.linalg.norm(fields[:, None] - fields[None], axis=-1).mean(axis=-1)
    path_gap = np.linalg.norm(paths[:, None] - paths[None], axis=-1).mean(axis=-1)
    image_gap = lm.path_distances(paths)[1:]  # the 7 symmetries other than the identity
    image_gap[:, ~off] = np.inf  # (symmetry, runner, other runner)
    nearest = image_gap.min(axis=0)
    test, train = list(league.test_ids), list(league.train_ids)
    return {
        "mean_position": paths.mean(axis=1).round(3).tolist(),
        "final_position": paths[:, -1].round(3).tolist(),
        "mean_speed": (np.linalg.norm(np.diff(paths, axis=1), axis=-1).mean(axis=1) / 0.1).round(3).tolist(),
        "orbit_turns": lm.orbit_turns(paths, anchors).round(2).tolist(),
        "mean_action": fields.mean(axis=1).round(3).tolist(),
        "min_pairwise_path_gap": float(path_gap[off].min()),
        "min_pairwise_action_gap": float(field_gap[off].min()),
        "test_nearest_train_path_gap": path_gap[np.ix_(test, train)].min(axis=1).round(3).tolist(),
        "nearest_symmetric_image": nearest.argmin(axis=1).tolist(),
        "nearest_symmetric_image_gap": nearest.min(axis=1).round(3).tolist(),
        "returns": lm.tagger_returns(paths),
    }


def fmt(values: list[float] | np.ndarray) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in values) + ")"


def v0_markdown(stats: dict, league: RunnerLeague) -> str:
    rows = [
        "| runner | split | anchor | pull | mean position | final position | mean speed | mean action "
        "| turns | return: tagger stays | goes to region | pursues |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i in range(league.size):
        split = "test" if i in league.test_ids else "train"
        rows.append(
            f"| {i} | {split} | {fmt(V0_ANCHORS[i])} | {stats['pull'][i]:.3f} "
            f"| {fmt(stats['mean_position'][i])} "
            f"| {fmt(stats['final_position'][i])} | {stats['mean_speed'][i]:.2f} "
            f"| {fmt(stats['mean_action'][i])} | {stats['orbit_turns'][i]:+.1f} "
            f"| {stats['returns']['stay_at_centre'][i]:.2f} "
            f"| {stats['returns']['go_to_region'][i]:.2f} "
            f"| {stats['returns']['pursuer'][i]:.2f} |"
        )
    return "\n".join(rows)


def run_v0(args: argparse.Namespace) -> None:
    start = time.perf_counter()
    pulls = v0_pulls(args)
    weights = to_weights(train(args, V0_ANCHORS, pulls, None), args.hidden)
    seconds = time.perf_counter() - start
    league = RunnerLeague(weights, V0_TRAIN_IDS, V0_TEST_IDS)
    arrays = {key: weights[key] for key in LAYER_KEYS}
    arrays.update(
        train_ids=V0_TRAIN_IDS,
        test_ids=V0_TEST_IDS,
        anchors=V0_ANCHORS.astype(np.float32),
        pull=pulls.astype(np.float32),
    )
    stats = measure(league, V0_ANCHORS, args.seed)
    stats["pull"] = pulls.round(4).tolist()
    stats["training_seconds"] = round(seconds, 1)
    write(args, arrays, stats)
    print(f"trained {league.size} runners in {seconds:.1f} s")
    print(v0_markdown(stats, league))
    for key in (
        "min_pairwise_path_gap",
        "min_pairwise_action_gap",
        "test_nearest_train_path_gap",
        "nearest_symmetric_image",
        "nearest_symmetric_image_gap",
    ):
        print(f"{key}: {stats[key]}")


def trained_candidates(args: argparse.Namespace, design: dict) -> dict[str, np.ndarray]:
    """Trains v1's or v2's candidates, or loads them from ``--candidates-cache`` if that file exists.

    The cache lets the selection and statistics be rerun without the half hour of training.
    """
    cache = args.candidates_cache
    if cache is not None and cache.exists():
        with np.load(cache) as data:
            return {key: data[key] for key in LAYER_KEYS}
    weights = to_weights(train(args, design["anchors"], design["pull"], design["spin"]), args.hidden)
    if cache is not None:
        save_npz(cache, weights)
    return weights


def run_orbits(args: argparse.Namespace) -> None:
    """v1 and v2: train the candidates, keep the training runners that satisfy the mirror rule against the
    held-out and validation runners, write the league (training runners first, held-out runners last)."""
    design = orbit_league_design(args)
    start, cpu_start = time.perf_counter(), time.process_time()
    weights = trained_candidates(args, design)
    seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    every = np.arange(len(design["pull"]))
    candidates = RunnerLeague(weights, every, np.array([], dtype=int))
    grid = lm.symmetric_grid(args.grid)
    paths = lm.centre_paths(candidates)
    distances = [lm.path_distances(paths), lm.action_distances(lm.action_fields(candidates, grid), grid)]
    test, validation = design["test_candidates"], design["validation_candidates"]
    excluded = np.concatenate([test, validation])
    kept = lm.choose_training(distances, design["train_candidates"], excluded, args.min_train)
    # League index -> candidate index: training runners first, then validation, then held out.
    order = np.concatenate([kept, validation, test])
    n_train, n_known = len(kept), len(kept) + len(validation)
    train_ids, test_ids = np.arange(n_train), np.arange(n_known, len(order))
    validation_ids = np.arange(n_train, n_known)
    league = RunnerLeague({k: w[order] for k, w in weights.items()}, train_ids, test_ids, validation_ids)
    anchors = design["anchors"][order]
    arrays = {key: league.weights[key] for key in LAYER_KEYS}
    arrays.update(train_ids=train_ids, test_ids=test_ids)
    if len(validation_ids):  # v1's file has no validation array (and stays byte for byte as it was)
        arrays["validation_ids"] = validation_ids
    arrays.update(
        anchors=anchors.astype(np.float32),
        pull=design["pull"][order].astype(np.float32),
        spin=design["spin"][order].astype(np.float32),
    )
    stats = lm.orbit_league_stats(
        league, anchors, design, order, [d[:, order][:, :, order] for d in distances]
    )
    stats["candidates"] = {
        "trained": len(every),
        "training_dropped": len(design["train_candidates"]) - len(kept),
    }
    stats["training_seconds"] = round(seconds, 1)
    stats["training_cpu_seconds"] = round(cpu_seconds, 1)
    stats["total_seconds"] = round(time.perf_counter() - start, 1)
    write(args, arrays, stats)
    print(f"trained {len(every)} candidates in {seconds:.1f} s; kept {len(kept)} training runners")
    print(lm.orbit_league_markdown(stats))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    (run_v0 if args.version == "v0" else run_orbits)(args)


if __name__ == "__main__":
    main()
