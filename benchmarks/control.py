"""Off-the-shelf Stable-Baselines3 agents, wrapped, on dynamics they never trained on.

    python -m benchmarks.control --study pendulum_sac          # one study: runs, then the report
    python -m benchmarks.control --study pendulum_sac --seeds 1 2 3 --contexts none fe
    python -m benchmarks.control --report                       # tables and figures of finished runs

Each study trains one SB3 algorithm, unchanged, on the train split of a hidden-parameter family with its
contexts appended to its observation — ``none``; ``fe``: the shipped encoder's coefficients from the
reset's example data; ``fe_online``: the same encoder, coefficients from the agent's own transitions
within the episode; ``oracle``: the true task, standardised by the training distribution's mean and std as
the coefficients are by theirs (so the comparison measures information, not input scaling) — and, in a
study whose task changes within an episode (``pendulum_changing_ppo``), ``fe_online_rls``: the online
coefficients by recursive least squares with forgetting (``RLS``), with the oracle following the task in
force. Every final model is evaluated through ``fe_envs.evaluation`` on the same 50 tasks of each split
(train, held-out test, OOD; with the study's task changes), deterministic actions. Learning curves
evaluate on 10 train-split tasks.

A run is (study, context, seed); its result and final model go to benchmarks/results/control/ and a
finished run is skipped, so a study spans sessions. During a run a checkpoint is written at every curve
point and ``--resume`` (the default) continues from it (SB3's learn(reset_num_timesteps=False); a resumed
SAC run restores its replay buffer, and is not bit-identical to an uninterrupted one).
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._output import RESULTS, command, machine, pyplot, save_figure, write_json, write_text

OUT = RESULTS / "control"
CONTEXTS = ("none", "fe", "fe_online", "fe_online_rls", "oracle")
STATIONARY_CONTEXTS = ("none", "fe", "fe_online", "oracle")
# fe_online_rls: recursive least squares with forgetting, every step a sample, a re-solve every 5. β = 0.9
# from benchmarks.nonstationary (training-distribution tasks, seeds 0-29): on the pendulum its held-out
# error was back within 1.2x of the stationary level soonest (30 steps; the default cadence: 175).
RLS = {"forgetting": 0.9, "update_every": 5, "sample_every": 1, "dense_steps": 0}
SPLITS = ("train", "test", "ood")
CURVE_TASKS = 10


@dataclass(frozen=True)
class Study:
    """One SB3 algorithm on one env id: its hyperparameters and budget, and where they came from."""

    env_id: str
    algo: str
    steps: int
    curve_every: int
    hyperparameters: dict[str, Any]
    source: str
    n_envs: int = 1
    normalize: bool = False
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    contexts: tuple[str, ...] = STATIONARY_CONTEXTS


STUDIES: dict[str, Study] = {
    # rl-zoo3's tuned Pendulum-v1 SAC (learning rate 1e-3) at its budget, 20k steps; SB3 defaults otherwise.
    "pendulum_sac": Study(
        "fe/PendulumHiP-v0", "SAC", 20_000, 2_000, {"learning_rate": 1e-3}, "rl-zoo3 Pendulum-v1"
    ),
    # rl-zoo3's tuned Pendulum-v1 PPO (4 envs, gSDE), at twice its 1e5 steps: the task varies here.
    "pendulum_ppo": Study(
        "fe/PendulumHiP-v0",
        "PPO",
        200_000,
        20_480,
        {
            "n_steps": 1024,
            "gae_lambda": 0.95,
            "gamma": 0.9,
            "n_epochs": 10,
            "ent_coef": 0.0,
            "learning_rate": 1e-3,
            "clip_range": 0.2,
            "use_sde": True,
            "sde_sample_freq": 4,
        },
        "rl-zoo3 Pendulum-v1",
        n_envs=4,
    ),
    # The pendulum whose task changes every 50 steps (issue 32): rl-zoo3's PPO at its own 1e5 budget, the
    # oracle following the task in force, today's online context against recursive least squares.
    "pendulum_changing_ppo": Study(
        "fe/PendulumHiP-v0",
        "PPO",
        100_000,
        20_480,
        {
            "n_steps": 1024,
            "gae_lambda": 0.95,
            "gamma": 0.9,
            "n_epochs": 10,
            "ent_coef": 0.0,
            "learning_rate": 1e-3,
            "clip_range": 0.2,
            "use_sde": True,
            "sde_sample_freq": 4,
        },
        "rl-zoo3 Pendulum-v1",
        n_envs=4,
        env_kwargs={"task_change_every": 50},
        contexts=("none", "fe_online", "fe_online_rls", "oracle"),
    ),
    # rl-zoo3's tuned HalfCheetah PPO (observation and reward normalisation), 1e6 steps.
    "cheetah_ppo": Study(
        "fe/HalfCheetahHiP-v0",
        "PPO",
        1_000_000,
        50_000,
        {
            "batch_size": 64,
            "n_steps": 512,
            "gamma": 0.98,
            "learning_rate": 2.0633e-05,
            "ent_coef": 0.000401762,
            "clip_range": 0.1,
            "n_epochs": 20,
            "gae_lambda": 0.92,
            "max_grad_norm": 0.8,
            "vf_coef": 0.58096,
            "policy_kwargs": "cheetah",  # log_std_init -2, no orthogonal init, ReLU, 256 x 256 (made below)
        },
        "rl-zoo3 HalfCheetah-v3",
        normalize=True,
    ),
}


@functools.cache
def task_scale(env_id: str, draws: int = 10_000) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the training distribution's tasks (drawn with the env's own sampler, seed 0)."""
    import gymnasium as gym

    env = gym.make(env_id, n_example_points=0)
    rng = np.random.default_rng(0)
    tasks = np.stack([env.unwrapped.sample_hidden_params(rng) for _ in range(draws)])
    env.close()
    return tasks.mean(axis=0), tasks.std(axis=0)


def make_wrap(study: Study, context: str) -> Any:
    """``env -> wrapped env`` for a context (the same stack in training and evaluation)."""
    from fe_envs.wrappers import FunctionEncodingWrapper, TaskContextWrapper
    from fe_envs.wrappers.pretrained import load_pretrained

    scale = task_scale(study.env_id) if context == "oracle" else None
    # One shipped encoder for every env of the stack, not one load per env.
    encoder = load_pretrained(study.env_id) if context.startswith("fe") else None

    # Where the task changes within an episode the oracle is told the task in force, not the reset's.
    follow = "task_change_every" in study.env_kwargs

    def wrap(env: Any) -> Any:
        if context == "fe":
            return FunctionEncodingWrapper(env, encoder)
        if context == "fe_online":
            return FunctionEncodingWrapper(env, encoder, source="online")
        if context == "fe_online_rls":
            return FunctionEncodingWrapper(env, encoder, source="online", **RLS)
        if context == "oracle":
            return TaskContextWrapper(env, task_scale=scale, follow=follow)
        return env

    return wrap


def env_kwargs(study: Study, context: str) -> dict[str, Any]:
    # Only the examples context reads the reset's example data; the others skip making it.
    return {**study.env_kwargs, **({} if context == "fe" else {"n_example_points": 0})}


def build(study: Study, context: str, seed: int, path: Path | None) -> tuple[Any, Any]:
    """The SB3 model and its vector env: new, or loaded from a checkpoint at ``path``."""
    import gymnasium as gym
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import fe_envs  # noqa: F401

    wrap = make_wrap(study, context)
    venv = make_vec_env(
        lambda: wrap(gym.make(study.env_id, **env_kwargs(study, context))), n_envs=study.n_envs, seed=seed
    )
    if study.normalize:
        venv = VecNormalize.load(str(path / "vecnormalize.pkl"), venv) if path else VecNormalize(venv)
    algo = getattr(sb3, study.algo)
    if path is not None:
        model = algo.load(path / "model.zip", env=venv, device="cpu")
        if study.algo == "SAC":
            model.load_replay_buffer(path / "replay_buffer.pkl")
        return model, venv
    hyper = dict(study.hyperparameters)
    if hyper.get("policy_kwargs") == "cheetah":
        hyper["policy_kwargs"] = {
            "log_std_init": -2,
            "ortho_init": False,
            "activation_fn": torch.nn.ReLU,
            "net_arch": {"pi": [256, 256], "vf": [256, 256]},
        }
    return algo("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyper), venv


def policy_of(model: Any, venv: Any) -> Any:
    """The evaluation policy: deterministic actions, through the training observation normaliser if any."""
    from stable_baselines3.common.vec_env import VecNormalize

    normalizer = venv if isinstance(venv, VecNormalize) else None

    def act(obs: np.ndarray) -> np.ndarray:
        if normalizer is not None:
            obs = normalizer.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    return act


def evaluate_all(study: Study, context: str, policy: Any, splits: tuple[str, ...], n_tasks: int) -> dict:
    from fe_envs.evaluation import evaluate
    from fe_envs.evaluation import splits as standard_splits

    out = {}
    for split in (s for s in splits if s in standard_splits(study.env_id)):
        result = evaluate(
            policy,
            study.env_id,
            split,
            wrap=make_wrap(study, context),
            n_tasks=n_tasks,
            env_kwargs=env_kwargs(study, context),
        )
        out[split] = {"returns": result.returns.tolist(), "tasks": result.tasks.tolist()}
    return out


def run_name(study: str, context: str, seed: int) -> str:
    return f"{study}-{context}-s{seed}"


def train(name: str, context: str, seed: int, resume: bool, out: Path, steps: int | None = None) -> dict:
    """One run: train with curve evaluations and checkpoints, then the final evaluation on every split.

    ``steps`` overrides the study's budget (and its curve interval becomes a third of it): smoke tests.
    """
    import dataclasses

    import torch

    torch.set_num_threads(1)  # one core per run: runs of a study go side by side on this machine
    study = STUDIES[name]
    if steps is not None:
        study = dataclasses.replace(study, steps=steps, curve_every=max(1, steps // 3))
    run = run_name(name, context, seed)
    checkpoint = out / "checkpoints" / run
    state_path = checkpoint / "state.json"
    state = json.loads(state_path.read_text()) if resume and state_path.exists() else None
    model, venv = build(study, context, seed, checkpoint if state else None)
    state = state or {"steps": [], "curve": [], "train_seconds": 0.0}
    done = state["steps"][-1] if state["steps"] else 0
    print(f"{run}: from step {done}", flush=True)
    while done < study.steps:
        chunk = min(study.curve_every, study.steps - done)
        start = time.perf_counter()
        model.learn(chunk, reset_num_timesteps=done == 0, progress_bar=False)
        state["train_seconds"] += time.perf_counter() - start
        done = int(model.num_timesteps)
        curve = evaluate_all(study, context, policy_of(model, venv), ("train",), CURVE_TASKS)
        state["steps"].append(done)
        state["curve"].append(float(np.mean(curve["train"]["returns"])))
        checkpoint.mkdir(parents=True, exist_ok=True)
        model.save(checkpoint / "model.zip")
        if study.algo == "SAC":
            model.save_replay_buffer(checkpoint / "replay_buffer.pkl")
        if study.normalize:
            venv.save(str(checkpoint / "vecnormalize.pkl"))
        write_json(state_path, state)
        print(f"{run}: {done} steps, curve return {state['curve'][-1]:.1f}", flush=True)
    start = time.perf_counter()
    final = evaluate_all(study, context, policy_of(model, venv), SPLITS, 50)
    save_policy(model, venv, out / "models" / run)
    result = {
        "study": name,
        "context": context,
        "seed": seed,
        "steps": done,
        "train_seconds": state["train_seconds"],
        "eval_seconds": time.perf_counter() - start,
        "curve": {"steps": state["steps"], "train_return": state["curve"]},
        "final": final,
        "command": command(
            "benchmarks.control", ["--study", name, "--contexts", context, "--seeds", str(seed)]
        ),
        "machine": machine(),
    }
    write_json(out / "runs" / f"{run}.json", result)
    shutil.rmtree(checkpoint, ignore_errors=True)
    return result


def save_policy(model: Any, venv: Any, stem: Path) -> None:
    """The acting part of a final model, small: the policy's weights without SAC's critics (and the
    observation normaliser's statistics); :func:`load_policy` rebuilds the model around them."""
    import torch

    from fe_envs.atomic import atomic_path

    stem.parent.mkdir(parents=True, exist_ok=True)
    weights = {k: v for k, v in model.policy.state_dict().items() if not k.startswith("critic")}
    with atomic_path(stem.with_suffix(".pt")) as tmp:
        torch.save(weights, tmp)
    if hasattr(venv, "obs_rms"):
        with atomic_path(stem.with_suffix(".vecnormalize.pkl")) as tmp:
            venv.save(str(tmp))


def load_policy(run: str, out: Path = OUT) -> Any:
    """The deterministic evaluation policy of a finished run, e.g. ``load_policy("pendulum_sac-fe-s1")``,
    for ``fe_envs.evaluation.evaluate`` on any split (its wrapper stack: ``make_wrap(study, context)``)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    name, context, seed = run.rsplit("-", 2)
    study = STUDIES[name]
    model, venv = build(study, context, int(seed.removeprefix("s")), None)
    missing, _ = model.policy.load_state_dict(torch.load(out / "models" / f"{run}.pt"), strict=False)
    if any(not key.startswith("critic") for key in missing):
        raise ValueError(f"{run}.pt lacks policy weights: {missing}")
    if study.normalize:
        venv = VecNormalize.load(str(out / "models" / f"{run}.vecnormalize.pkl"), venv.venv)
        venv.training = False
    return policy_of(model, venv)


def load_runs(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]


def report(runs: list[dict], out: Path) -> dict:
    """Per study: IQM with intervals per context and split, paired comparisons, the curves' figure."""
    from fe_envs.evaluation import iqm, paired_difference, probability_of_improvement

    studies: dict[str, Any] = {}
    for name in STUDIES:
        mine = [r for r in runs if r["study"] == name]
        if not mine:
            continue
        by_context = {
            c: sorted((r for r in mine if r["context"] == c), key=lambda r: r["seed"]) for c in CONTEXTS
        }
        by_context = {c: rs for c, rs in by_context.items() if rs}
        splits = [s for s in SPLITS if all(s in r["final"] for r in mine)]
        scores = {
            c: {s: np.array([r["final"][s]["returns"] for r in rs]) for s in splits}
            for c, rs in by_context.items()
        }
        entry: dict[str, Any] = {
            "study": STUDIES[name].__dict__ | {"hyperparameters": dict(STUDIES[name].hyperparameters)},
            "splits": splits,
            # What the runs took: the study's budget, or a smaller --steps override.
            "steps_run": sorted({r["steps"] for r in mine}),
            "seeds": {c: [r["seed"] for r in rs] for c, rs in by_context.items()},
            "iqm": {c: {s: iqm(v) for s, v in per.items()} for c, per in scores.items()},
            "comparisons": {},
            "train_seconds": {
                c: float(np.mean([r["train_seconds"] for r in rs])) for c, rs in by_context.items()
            },
        }
        for x, y in (
            ("fe", "none"),
            ("fe_online", "none"),
            ("oracle", "none"),
            ("fe", "oracle"),
            ("fe_online", "fe"),
            ("fe_online_rls", "fe_online"),
            ("fe_online_rls", "none"),
            ("oracle", "fe_online_rls"),
        ):
            if x in scores and y in scores:
                entry["comparisons"][f"{x} - {y}"] = {
                    s: paired_difference(scores[x][s], scores[y][s])
                    | {"probability_of_improvement": probability_of_improvement(scores[x][s], scores[y][s])}
                    for s in splits
                }
        if {"fe", "none", "oracle"} <= scores.keys():
            entry["gap_closed"] = {
                s: _gap_closed(
                    entry["iqm"]["none"][s]["iqm"],
                    entry["iqm"]["fe"][s]["iqm"],
                    entry["iqm"]["oracle"][s]["iqm"],
                )
                for s in splits
            }
        entry["curves"] = {c: [r["curve"] for r in rs] for c, rs in by_context.items()}
        studies[name] = entry
        _plot(name, entry, out / f"{name}.png")
    return studies


def _gap_closed(none: float, fe: float, oracle: float) -> float | None:
    return None if oracle <= none else (fe - none) / (oracle - none)


def _plot(name: str, entry: dict, path: Path) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for context, curves in entry["curves"].items():
        # Seeds on one grid (a run resumed under another curve interval has its points elsewhere).
        steps = np.asarray(max((c["steps"] for c in curves), key=len))
        values = np.array([np.interp(steps, c["steps"], c["train_return"]) for c in curves])
        line = axes[0].plot(steps, np.median(values, axis=0), label=context)[0]
        axes[0].fill_between(steps, values.min(axis=0), values.max(axis=0), color=line.get_color(), alpha=0.2)
    axes[0].set(
        xlabel="environment steps", ylabel=f"mean return, {CURVE_TASKS} train tasks", title="learning"
    )
    axes[0].legend(fontsize=8)
    width = 0.8 / max(1, len(entry["iqm"]))
    for i, (context, per) in enumerate(entry["iqm"].items()):
        points = np.array([per[s]["iqm"] for s in entry["splits"]])
        errors = np.array(
            [[per[s]["iqm"] - per[s]["low"], per[s]["high"] - per[s]["iqm"]] for s in entry["splits"]]
        ).T
        axes[1].bar(
            np.arange(len(entry["splits"])) + i * width, points, width, yerr=errors, label=context, capsize=3
        )
    axes[1].set_xticks(np.arange(len(entry["splits"])) + width * (len(entry["iqm"]) - 1) / 2, entry["splits"])
    axes[1].set(ylabel="IQM return (95 % CI)", title="final models, 50 tasks a split")
    fig.suptitle(f"{name}: {STUDIES[name].algo} on {STUDIES[name].env_id}")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def markdown(studies: dict) -> str:
    lines = ["# Off-the-shelf SB3 agents, wrapped (benchmarks/control.py)", ""]
    for name, entry in studies.items():
        study = STUDIES[name]
        budget = f"{study.steps:,} steps"
        if min(entry.get("steps_run", [study.steps])) < study.steps:  # PPO rounds up to whole rollouts
            budget = f"{', '.join(f'{s:,}' for s in entry['steps_run'])} steps (the study's: {study.steps:,})"
        lines += [f"## {name}: {study.algo} on {study.env_id}, {budget} ({study.source} hyperparameters)", ""]
        lines += ["| context | seeds | " + " | ".join(f"{s} IQM [95 % CI]" for s in entry["splits"]) + " |"]
        lines += ["|---|---|" + "---|" * len(entry["splits"])]
        for context, per in entry["iqm"].items():
            cells = [
                f"{per[s]['iqm']:.1f} [{per[s]['low']:.1f}, {per[s]['high']:.1f}]" for s in entry["splits"]
            ]
            lines += [f"| {context} | {len(entry['seeds'][context])} | " + " | ".join(cells) + " |"]
        lines += [
            "",
            "| comparison | "
            + " | ".join(f"{s}: IQM diff [95 % CI], P(improvement)" for s in entry["splits"])
            + " |",
        ]
        lines += ["|---|" + "---|" * len(entry["splits"])]
        for pair, per in entry["comparisons"].items():
            cells = [
                f"{per[s]['difference']:+.1f} [{per[s]['low']:+.1f}, {per[s]['high']:+.1f}], "
                f"{per[s]['probability_of_improvement']['probability']:.2f}"
                for s in entry["splits"]
            ]
            lines += [f"| {pair} | " + " | ".join(cells) + " |"]
        if entry.get("gap_closed"):
            gaps = ", ".join(
                f"{s} {g:.0%}" if g is not None else f"{s} n/a" for s, g in entry["gap_closed"].items()
            )
            lines += ["", f"Share of the none → oracle gap that fe closes: {gaps}."]
        lines += [""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", choices=sorted(STUDIES), action="append", help="studies to run")
    parser.add_argument("--contexts", nargs="+", choices=CONTEXTS, help="default: the study's contexts")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--no-resume", dest="resume", action="store_false", help="restart unfinished runs")
    parser.add_argument("--report", action="store_true", help="only write the report of finished runs")
    parser.add_argument("--steps", type=int, help="override the studies' budgets (smoke tests)")
    parser.add_argument(
        "--out", type=Path, default=OUT, help="runs, models and the report (default: %(default)s)"
    )
    args = parser.parse_args()
    out = args.out
    if not args.report:
        for name in args.study or []:
            for seed in args.seeds:
                for context in args.contexts or STUDIES[name].contexts:
                    if (out / "runs" / f"{run_name(name, context, seed)}.json").exists():
                        print(f"{run_name(name, context, seed)}: finished, skipped")
                        continue
                    train(name, context, seed, args.resume, out, args.steps)
    studies = report(load_runs(out), out)
    expected = {name: len(STUDIES[name].contexts) * 3 for name in studies}
    payload = {
        # Every context's 3 seeds, at the study's own budget.
        "complete": {
            name: sum(len(v) for v in e["seeds"].values()) >= expected[name]
            and min(e["steps_run"]) >= STUDIES[name].steps
            for name, e in studies.items()
        },
        "studies": studies,
        "machine": machine(),
    }
    write_json(out / "control.json", payload)
    write_text(out / "control.md", markdown(studies))
    print(markdown(studies))


if __name__ == "__main__":
    main()
