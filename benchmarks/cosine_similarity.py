"""Do similar hidden parameters give similar encodings? The paper's Figure 5, on fe/HalfCheetahHiP-v0.

Usage:
    python -m benchmarks.cosine_similarity [--encoder PATH] [--train] [--points 4000] [--values 11]
                                           [--tiny] [--out-dir benchmarks/results] [--threads 1]

Each of the 14 hidden parameters is swept over ``--values`` ratios spanning its training range, the
others held at 1. A fixed set of ``--points`` (state, action) inputs is simulated one step under each
swept dynamics, and the encoder turns each set of transitions into coefficients. Per parameter:

- ``cosine``: the pairwise cosine similarity of the coefficient vectors (the paper's heatmaps), and
  ``cosine_centred``, the same after subtracting the mean coefficients of 50 random training-range
  dynamics (on the same inputs);
- ``spearman``: the rank correlation, over all pairs of sweep values, between |Δratio| and the encoding
  distance 1 − cosine (1: the encoding drifts monotonically as the parameter moves apart);
- ``encoding_distance``: RMS distance of the standardised coefficients (c − mean)/std, with the mean
  and std of those random dynamics' coefficients, from the default dynamics' (every ratio 1), at each
  sweep value;
  ``encoding_per_ratio`` its mean over the sweep of distance / |ratio − 1|; ``encoding_range`` its mean;
- ``dynamics_distance``: the ground truth, the RMS change of Δobs itself (in the encoder's y units)
  from the default dynamics at each sweep value; ``dynamics_per_ratio`` and ``dynamics_range`` likewise.

Parameters are ranked by ``encoding_per_ratio`` (and by ``encoding_range``; the dynamics' own ranking is
the reference; ``ranking_agreement`` is the rank correlation of the two). ``spearman_encoding_vs_dynamics``
pools every sweep point: does the encoding move as far as the dynamics do?

What training buys: the same analysis for an untrained encoder (random initialisation, the same
architecture and normalisation statistics) under ``untrained``, and ``linear_probe``: a ridge probe
predicting the 14 hidden ratios (their logs) from each representation of held-out dynamics (random
training-range dynamics drawn afresh: 300 probe-training and 100 test functions), R² per parameter, for
the trained encoder's coefficients, the untrained encoder's, and raw example statistics (the mean and
std of Δobs per dimension); with it each encoder's reconstruction MSE of the test functions.

The encoder is ``--encoder PATH``, else the shipped fe_envs/assets/encoders/half_cheetah_hip.pt, else
(or with ``--train``) a quick one trained here with the shipped recipe's architecture.

Outputs: cosine_similarity.json, cosine_similarity.png (one heatmap per parameter on a shared colour
scale, and the per-parameter effects), cosine_similarity_untrained.png (the same for the untrained
encoder) and cosine_similarity_probe.png (R² per parameter) in ``--out-dir``, with suffix ``_tiny``
under ``--tiny``.

JSON keys:
    meta: date, python, platform, cpu, torch, torch_threads, command, wall_s
    encoder: {source, path, sha256, config, trained_method}
    settings: {points, values, reference_functions, seed}
    parameters: {name: {ratios, default_value, unit, cosine (values × values), cosine_centred, spearman,
        encoding_distance, encoding_per_ratio, encoding_range, dynamics_distance, dynamics_per_ratio,
        dynamics_range}}
    ranking: {by_encoding_per_ratio, by_encoding_range, by_dynamics_per_ratio, by_dynamics_range} (names,
        largest effect first)
    spearman_encoding_vs_dynamics: float
    ranking_agreement: {per_ratio, range}: Spearman's ρ over the parameters between the encoding's and
        the dynamics' effect sizes
    untrained: {encoder: {source, config}, parameters, ranking, spearman_encoding_vs_dynamics,
        ranking_agreement} (as above, for the untrained encoder)
    linear_probe: {train_functions, test_functions, points, target, features: {trained | untrained |
        example_statistics: {dim, alpha (ridge penalty chosen by 5-fold CV), r2 {name: R²}, r2_median,
        small_probe {train_functions, alpha, r2, r2_median}, reconstruction_mse (encoders only)}}}
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import fe_envs  # noqa: F401
from benchmarks import _output
from fe_envs.collect import collect
from fe_envs.encoder import FunctionEncoder
from fe_envs.envs import cheetah_params as params
from fe_envs.train_encoder import RECIPES
from fe_envs.wrappers.pretrained import ENCODER_DIR, PRETRAINED

RESULTS = str(_output.RESULTS)
ENV_ID = "fe/HalfCheetahHiP-v0"
SHIPPED = os.path.normpath(os.path.join(ENCODER_DIR, f"{PRETRAINED[ENV_ID]}.pt"))


def quick_encoder(tiny: bool, seed: int = 0) -> FunctionEncoder:
    """An encoder of the shipped recipe's architecture, trained briefly on freshly collected functions."""
    recipe = RECIPES[ENV_ID]
    n_functions, n_points, n_steps = (8, 300, 5) if tiny else (60, 2000, 400)
    config = dict(recipe.encoder)
    if tiny:
        config.update(n_basis=8, hidden_size=32, n_layers=2)
    with tempfile.TemporaryDirectory() as tmp:
        data = collect(
            ENV_ID,
            n_functions,
            n_points,
            os.path.join(tmp, "data.npz"),
            test_fraction=0.0,
            seed=seed,
            progress=False,
        )
    xs = np.broadcast_to(data["x"], (n_functions, *data["x"].shape))
    torch.manual_seed(seed)
    encoder = FunctionEncoder(**config)
    n_examples = min(recipe.n_examples or n_points // 2, n_points // 2)
    n_queries = min(recipe.n_queries or n_points // 2, n_points - n_examples)
    encoder.fit(
        xs,
        data["y"],
        n_steps=n_steps,
        functions_per_step=min(recipe.functions_per_step, n_functions),
        n_examples=n_examples,
        n_queries=n_queries,
        lr=recipe.lr,
        seed=seed,
        progress=False,
    )
    return encoder


def sha256(path: str) -> str:
    """The file's digest, so a result names the exact encoder it measured."""
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def ranks(values: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 with ties given their mean rank (as Spearman's ρ needs)."""
    order = np.argsort(values, kind="stable")
    r = np.empty(len(values))
    r[order] = np.arange(len(values))
    for value in np.unique(values):
        tied = values == value
        r[tied] = r[tied].mean()
    return r


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = ranks(np.asarray(a, float)), ranks(np.asarray(b, float))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def cosine(c: np.ndarray) -> np.ndarray:
    """Pairwise cosine similarity of the rows of c (v, K)."""
    unit = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)
    return np.clip(unit @ unit.T, -1.0, 1.0)


def sweep(
    encoder: FunctionEncoder, n_points: int, n_values: int, n_reference: int, seed: int
) -> dict[str, Any]:
    env = gym.make(ENV_ID, n_example_points=0).unwrapped
    env.reset(seed=seed)
    x = env.example_transitions(n_points, np.random.default_rng(seed))["x"]
    y_scale = encoder.y_scale.cpu().numpy()

    def transitions(ratios: dict[str, float] | None) -> tuple[np.ndarray, np.ndarray]:
        env.reset(options=None if ratios is None else {"hidden_params": ratios})  # None: random dynamics
        y = env.simulate_transitions(x).astype(np.float32)
        return encoder.compute_coefficients(x, y).reshape(-1), y

    # The unit of encoding distance: the spread of the coefficients of random training-range dynamics on
    # these same inputs (computed here, so that every encoder is measured alike, whether or not its
    # file carries coefficient statistics).
    reference = np.stack([transitions(None)[0] for _ in range(n_reference)])
    mean, std = reference.mean(0), np.maximum(reference.std(0), 1e-8)
    c_default, y_default = transitions({})
    z_default = (c_default - mean) / std
    out: dict[str, Any] = {}
    for param in params.HIDDEN_PARAMETERS:
        ratios = np.linspace(*param.train, n_values)
        cs, ys = zip(*(transitions({param.name: float(r)}) for r in ratios), strict=True)
        c = np.stack(cs)
        cos = cosine(c)
        i, j = np.triu_indices(n_values, k=1)
        z = (c - mean) / std
        encoding = np.sqrt(np.mean((z - z_default) ** 2, axis=1))
        dynamics = np.array([np.sqrt(np.mean(((y - y_default) / y_scale) ** 2)) for y in ys])
        moved = np.abs(ratios - 1.0) > 1e-9  # the default itself, where a sweep passes through it
        out[param.name] = {
            "ratios": ratios.tolist(),
            "default_value": param.default,
            "unit": param.unit,
            "cosine": cos.tolist(),
            "cosine_centred": cosine(c - mean).tolist(),
            # Rounded so that pairs the same number of grid steps apart tie exactly (linspace's last bits
            # would otherwise rank them arbitrarily).
            "spearman": spearman(np.round(np.abs(ratios[i] - ratios[j]), 9), 1.0 - cos[i, j]),
            "encoding_distance": encoding.tolist(),
            "encoding_per_ratio": float(np.mean(encoding[moved] / np.abs(ratios[moved] - 1.0))),
            "encoding_range": float(np.mean(encoding)),
            "dynamics_distance": dynamics.tolist(),
            "dynamics_per_ratio": float(np.mean(dynamics[moved] / np.abs(ratios[moved] - 1.0))),
            "dynamics_range": float(np.mean(dynamics)),
        }
    env.close()
    return out


def untrained_like(encoder: FunctionEncoder, seed: int) -> FunctionEncoder:
    """A randomly initialised encoder of ``encoder``'s architecture and normalisation: what training buys."""
    torch.manual_seed(seed)
    untrained = FunctionEncoder(**encoder.config)
    untrained.set_normalization(encoder.x_mean, encoder.x_std, encoder.y_scale)
    return untrained.eval()


def analyse(
    encoder: FunctionEncoder, n_points: int, n_values: int, n_reference: int, seed: int
) -> dict[str, Any]:
    """The sweeps of one encoder, the parameters' rankings and their agreement with the dynamics'."""
    parameters = sweep(encoder, n_points, n_values, n_reference, seed)

    def by(key: str) -> list[str]:
        return sorted(parameters, key=lambda n: -parameters[n][key])

    pooled_encoding = np.concatenate([p["encoding_distance"] for p in parameters.values()])
    pooled_dynamics = np.concatenate([p["dynamics_distance"] for p in parameters.values()])
    return {
        "parameters": parameters,
        "ranking": {
            f"by_{key}": by(key)
            for key in ("encoding_per_ratio", "encoding_range", "dynamics_per_ratio", "dynamics_range")
        },
        "spearman_encoding_vs_dynamics": spearman(pooled_encoding, pooled_dynamics),
        # Does the encoder rank the parameters as the dynamics do? Spearman's ρ over the 14 parameters.
        "ranking_agreement": {
            key: spearman(
                *(
                    np.array([p[f"{side}_{key}"] for p in parameters.values()])
                    for side in ("encoding", "dynamics")
                )
            )
            for key in ("per_ratio", "range")
        },
    }


# Ridge penalties the probe chooses from, by 5-fold cross-validation on its training functions.
PROBE_ALPHAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)


def _ridge(features: np.ndarray, targets: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights and intercept of ridge regression, (p, t) and (t,), on standardised features."""
    mean = targets.mean(0)
    gram = features.T @ features + alpha * np.eye(features.shape[1])
    return np.linalg.solve(gram, features.T @ (targets - mean)), mean


def probe_r2(
    train_x: np.ndarray, train_y: np.ndarray, test_x: np.ndarray, test_y: np.ndarray
) -> dict[str, Any]:
    """R² per target of a ridge probe fitted on the training functions, scored on the test functions."""
    mu, sd = train_x.mean(0), np.maximum(train_x.std(0), 1e-8)
    train_x, test_x = (train_x - mu) / sd, (test_x - mu) / sd
    folds = np.arange(len(train_x)) % 5

    def cv_error(alpha: float) -> float:
        error = 0.0
        for k in range(5):
            w, b = _ridge(train_x[folds != k], train_y[folds != k], alpha)
            error += float(np.sum((train_x[folds == k] @ w + b - train_y[folds == k]) ** 2))
        return error

    alpha = min(PROBE_ALPHAS, key=cv_error)
    w, b = _ridge(train_x, train_y, alpha)
    residual = np.sum((test_x @ w + b - test_y) ** 2, axis=0)
    total = np.sum((test_y - test_y.mean(0)) ** 2, axis=0)
    r2 = 1.0 - residual / np.maximum(total, 1e-12)
    return {
        "alpha": alpha,
        "r2": dict(zip(params.NAMES, r2.tolist(), strict=True)),
        "r2_median": float(np.median(r2)),
    }


# Probe training functions of the small-sample probe: what a representation gives from few labels.
SMALL_PROBE = 30


def linear_probe(
    encoders: dict[str, FunctionEncoder], n_points: int, n_train: int, n_test: int, seed: int
) -> dict[str, Any]:
    """How linearly the 14 hidden ratios can be read off each representation of held-out dynamics.

    Random training-range dynamics (drawn afresh, so unseen by any encoder) are simulated on one fixed
    set of inputs; a ridge probe maps each representation to the log ratios on ``n_train`` of them (and
    on their first ``SMALL_PROBE``) and is scored by R² on the other ``n_test``. Representations: each
    encoder's coefficients, and raw example statistics (the per-dimension mean and standard deviation of
    Δobs over the examples). Each encoder's reconstruction error is measured on the same test functions:
    coefficients from the first half of the inputs, MSE (y / y_scale units) on the second half.
    """
    env = gym.make(ENV_ID, n_example_points=0).unwrapped
    env.reset(seed=seed + 1)  # other dynamics than the sweeps' reference set
    x = env.example_transitions(n_points, np.random.default_rng(seed + 1))["x"]
    half = n_points // 2
    features: dict[str, list[np.ndarray]] = {name: [] for name in (*encoders, "example_statistics")}
    reconstruction: dict[str, list[float]] = {name: [] for name in encoders}
    tasks = []
    for i in range(n_train + n_test):
        env.reset()
        y = env.simulate_transitions(x).astype(np.float32)
        tasks.append(env.task.copy())
        for name, encoder in encoders.items():
            features[name].append(encoder.compute_coefficients(x, y).reshape(-1))
            if i >= n_train:
                predicted = encoder.predict(x[half:], encoder.compute_coefficients(x[:half], y[:half]))
                scale = encoder.y_scale.cpu().numpy()
                reconstruction[name].append(float(np.mean(((predicted - y[half:]) / scale) ** 2)))
        features["example_statistics"].append(np.concatenate([y.mean(0), y.std(0)]))
    env.close()
    targets = np.log(np.stack(tasks))  # ratios act multiplicatively; their logs are the natural scale

    def probe(f: list[np.ndarray], n: int) -> dict[str, Any]:
        return probe_r2(np.stack(f[:n]), targets[:n], np.stack(f[n_train:]), targets[n_train:])

    out: dict[str, Any] = {}
    for name, f in features.items():
        small = probe(f, min(SMALL_PROBE, n_train))
        out[name] = {
            "dim": int(f[0].shape[0]),
            **probe(f, n_train),
            "small_probe": {"train_functions": min(SMALL_PROBE, n_train), **small},
        }
        if name in reconstruction:
            out[name]["reconstruction_mse"] = float(np.median(reconstruction[name]))
    return {
        "train_functions": n_train,
        "test_functions": n_test,
        "points": n_points,
        "target": "log of each hidden ratio",
        "features": out,
    }


def plot_probe(probe: dict[str, Any], path: str, title: str) -> None:
    plt = _output.pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.2))
    names = list(params.NAMES)
    width = 0.8 / len(probe["features"])
    for i, (label, f) in enumerate(probe["features"].items()):
        r2 = [max(f["r2"][n], -0.5) for n in names]  # very negative R² are drawn at -0.5
        ax.bar(
            np.arange(len(names)) + (i - 1) * width, r2, width, label=f"{label} (median {f['r2_median']:.2f})"
        )
    ax.set_xticks(np.arange(len(names)), names, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("held-out R²")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    _output.save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot(parameters: dict[str, Any], ranking: dict[str, list[str]], path: str, title: str) -> None:
    plt = _output.pyplot()
    names = list(parameters)
    low = min(float(np.min(p["cosine"])) for p in parameters.values())
    fig, axes = plt.subplots(3, 5, figsize=(18, 10.5))
    fig.subplots_adjust(left=0.04, right=0.9, bottom=0.06, top=0.9, wspace=0.45, hspace=0.35)
    image = None
    for ax, name in zip(axes.flat, names, strict=False):  # the last panel is the bar chart
        p = parameters[name]
        image = ax.imshow(p["cosine"], vmin=low, vmax=1.0, cmap="viridis", origin="lower")
        ticks = np.arange(len(p["ratios"]))[:: max(1, len(p["ratios"]) // 5)]
        ax.set_xticks(ticks, [f"{p['ratios'][t]:.3g}" for t in ticks], fontsize=7)
        ax.set_yticks(ticks, [f"{p['ratios'][t]:.3g}" for t in ticks], fontsize=7)
        ax.set_title(f"{name}  ρ={p['spearman']:.2f}", fontsize=9)
    fig.colorbar(image, cax=fig.add_axes((0.925, 0.2, 0.012, 0.6)), label="cosine similarity of encodings")
    bar = axes.flat[len(names)]
    order = ranking["by_encoding_per_ratio"]
    y = np.arange(len(order))
    enc = np.array([parameters[n]["encoding_per_ratio"] for n in order])
    dyn = np.array([parameters[n]["dynamics_per_ratio"] for n in order])
    bar.barh(y - 0.2, enc / enc.max(), 0.4, label="encoding")
    bar.barh(y + 0.2, dyn / dyn.max(), 0.4, label="dynamics (truth)")
    bar.set_yticks(y, order, fontsize=7)
    bar.invert_yaxis()
    bar.set_xlabel("change per unit ratio (÷ largest)", fontsize=8)
    bar.legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    _output.save_figure(fig, path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--encoder", default=None, help="a saved FunctionEncoder (default: the shipped one)")
    parser.add_argument("--train", action="store_true", help="train a quick encoder here instead")
    parser.add_argument("--points", type=int, default=None, help="(state, action) inputs (default 4000)")
    parser.add_argument("--values", type=int, default=None, help="ratios per parameter sweep (default 11)")
    parser.add_argument("--tiny", action="store_true", help="seconds-long sizes, for tests")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", default=RESULTS)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    n_points = args.points or (200 if args.tiny else 4000)
    n_values = args.values or (3 if args.tiny else 11)
    path = args.encoder or SHIPPED
    if args.train or (args.encoder is None and not os.path.exists(path)):
        encoder, source, path = quick_encoder(args.tiny, args.seed), "trained here (quick)", None
    else:
        encoder, source = FunctionEncoder.load(path), "file"
    encoder.eval()
    n_reference = 5 if args.tiny else 50
    untrained = untrained_like(encoder, args.seed)
    trained_analysis = analyse(encoder, n_points, n_values, n_reference, args.seed)
    untrained_analysis = analyse(untrained, n_points, n_values, n_reference, args.seed)
    n_train, n_test = (12, 8) if args.tiny else (300, 100)
    probe = linear_probe({"trained": encoder, "untrained": untrained}, n_points, n_train, n_test, args.seed)
    payload = {
        "meta": {
            **_output.machine(),
            "torch_threads": torch.get_num_threads(),
            "command": _output.command("benchmarks.cosine_similarity", argv),
            "wall_s": round(time.perf_counter() - start, 1),
        },
        "encoder": {
            "source": source,
            "path": path and os.path.relpath(path),
            "sha256": path and sha256(path),
            "config": encoder.config,
            "trained_method": encoder.trained_method,
        },
        "settings": {
            "points": n_points,
            "values": n_values,
            "reference_functions": n_reference,
            "seed": args.seed,
        },
        **trained_analysis,
        "untrained": {
            "encoder": {
                "source": f"random initialisation (torch seed {args.seed}), the trained encoder's "
                "architecture and normalisation statistics",
                "config": untrained.config,
            },
            **untrained_analysis,
        },
        "linear_probe": probe,
    }
    stem = os.path.join(args.out_dir, "cosine_similarity" + ("_tiny" if args.tiny else ""))
    _output.write_json(stem + ".json", payload)
    title = (
        f"{ENV_ID}: cosine similarity of encodings along each hidden parameter (others at 1), "
        f"{n_points} inputs; encoder: {os.path.basename(path) if path else source}"
    )
    for analysis, suffix, name in (
        (payload, "", "trained"),
        (payload["untrained"], "_untrained", "untrained"),
    ):
        plot(analysis["parameters"], analysis["ranking"], stem + suffix + ".png", f"{title} ({name})")
        print(
            f"{name}: parameters by encoding change per unit ratio: "
            + ", ".join(
                f"{n} {analysis['parameters'][n]['encoding_per_ratio']:.3f} "
                f"(ρ {analysis['parameters'][n]['spearman']:.2f})"
                for n in analysis["ranking"]["by_encoding_per_ratio"]
            )
        )
    plot_probe(
        probe, stem + "_probe.png", f"{ENV_ID}: linear probe of the 14 hidden ratios, held-out dynamics"
    )
    print(
        "linear probe R² (median over parameters; with 30 probe functions): "
        + ", ".join(
            f"{k} {v['r2_median']:.3f} ({v['small_probe']['r2_median']:.3f})"
            for k, v in probe["features"].items()
        )
    )
    print(
        "reconstruction MSE of held-out dynamics: "
        + ", ".join(f"{k} {probe['features'][k]['reconstruction_mse']:.4f}" for k in ("trained", "untrained"))
    )
    print(f"by the dynamics' own change: {', '.join(payload['ranking']['by_dynamics_per_ratio'])}")
    print(f"wrote {stem}.json ({payload['meta']['wall_s']:.0f} s)")
    return payload


if __name__ == "__main__":
    main()
