"""How finished Ms. Pac-Man DQN runs miss their goals: caught by a ghost, or out of time, and how far off.

For every DQN run of a Pac-Man study's work folder (``<work-dir>/runs/<variant>__<seed>/<run>/checkpoint.pt``,
the final weights), the script plays the run's final evaluation again (every training and held-out goal
once, the same reset seeds, greedily) and classes each episode: reached the goal, caught, or stopped by
the 50-step limit (with the distance left), and gives the success rate by the length of the goal's
shipped path (fe_envs/assets/ms_pacman: the fewest steps the goal search found). It first checks that the
replay gives the success rate the run's summary reports, so the classes describe the evaluation that was
published.

Usage (about 1 min per run on one core)::

    OMP_NUM_THREADS=1 python scripts/pacman_outcomes.py --work-dir DIR \\
        --out benchmarks/results/pacman_outcomes.json
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import time
from pathlib import Path

import numpy as np
import torch
import tyro

import fe_envs  # noqa: F401  (registers the environments)
from fe_envs import rl
from fe_envs.atomic import atomic_path
from fe_envs.envs.pacman_goals import load_goal_set

DQN_PATH = Path(__file__).resolve().parents[1] / "agents" / "dqn.py"
# Bins of the shipped path's length (env steps from the start to the goal; the episode allows 50).
PATH_BINS = ((0, 19), (20, 29), (30, 39), (40, 50))


def path_steps() -> dict[tuple[float, float], int]:
    """Each goal's shipped path length, by its position."""
    goal_set = load_goal_set()
    pairs = zip(goal_set.goals, goal_set.goal_steps, strict=True)
    return {(float(x), float(y)): int(n) for (x, y), n in pairs}


def dqn_module():
    spec = importlib.util.spec_from_file_location("dqn", DQN_PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def replay(dqn, checkpoint_path: Path) -> dict:
    """The run's final evaluation, played again with its final weights: per split, the summary metrics
    and the outcome classes."""
    state = torch.load(checkpoint_path, map_location="cpu", weights_only=True)
    args = tyro.cli(dqn.Args, args=[])
    known = {f.name for f in dataclasses.fields(args)}
    args = dataclasses.replace(args, **{k: v for k, v in state["args"].items() if k in known})
    if args.context == "transformer":
        raise ValueError(f"{checkpoint_path}: --context transformer runs are not replayed here")
    encoder, _ = rl.load_run_encoder(args)
    evaluations = rl.goal_evaluations(args, encoder)
    probe = rl.make_vec(args.env_id, 1, args, encoder, {})
    base_space, dims = rl.observation_layout(probe)
    n_actions = int(probe.single_action_space.n)
    probe.close()
    q_network = dqn.Agent(base_space, dims[1], n_actions, args)
    q_network.load_state_dict(state["state_dicts"]["q_network"])
    q_network.eval()
    act = dqn.greedy(q_network, dims, torch.device("cpu"))
    result, steps_of = {"global_step": int(state["global_step"])}, path_steps()
    for name, evaluation in evaluations.items():
        metrics = evaluation.run(act, args.seed + rl.EVAL_SEED_OFFSET)
        episodes = evaluation.episodes
        timed_out = [e for e in episodes if not e["success"] and not e["caught"]]
        result[name] = {
            "success_rate": metrics["success_rate"],
            "caught_rate": metrics["caught_rate"],
            "time_limit_rate": len(timed_out) / len(episodes),
            "time_limit_distance_px": summary([e["distance"] for e in timed_out]),
            "caught_distance_px": summary([e["distance"] for e in episodes if e["caught"]]),
            "success_length": summary([e["length"] for e in episodes if e["success"]]),
            "success_rate_by_path_steps": {},
        }
        for low, high in PATH_BINS:
            hits = [e["success"] for e in episodes if low <= steps_of[tuple(e["goal"])] <= high]
            result[name]["success_rate_by_path_steps"][f"{low}-{high}"] = {
                "goals": len(hits),
                "success_rate": float(np.mean(hits)) if hits else None,
            }
        evaluation.close()
    return result


def summary(values: list[float]) -> dict | None:
    """Median, min and max (None for no values)."""
    if not values:
        return None
    return {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work-dir", type=Path, required=True, help="the study's --work-dir")
    parser.add_argument("--finished", type=Path, default=Path("benchmarks/results/finished/pacman"),
                        help="the finished runs' summaries (the check)")  # fmt: skip
    parser.add_argument("--variants", default="fe,oracle,fe_plain,none", help="DQN variants, comma-separated")
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here (default: print it)")
    options = parser.parse_args()
    dqn, runs, skipped, start = dqn_module(), {}, [], time.time()
    for variant in options.variants.split(","):
        for summary_path in sorted(options.finished.glob(f"{variant}__*.json")):
            name = summary_path.stem
            finished = json.loads(summary_path.read_text())
            published = finished["eval"]
            checkpoint = options.work_dir / "runs" / name / finished["run_name"] / "checkpoint.pt"
            if not checkpoint.is_file():
                print(f"{name}: skipped, no {checkpoint}")
                skipped.append(name)
                continue
            played = replay(dqn, checkpoint)
            for split in ("train", "test"):
                if not np.isclose(played[split]["success_rate"], published[split]["success_rate"]):
                    raise RuntimeError(
                        f"{name}: the replay's {split} success rate {played[split]['success_rate']:.3f} is"
                        f" not the summary's {published[split]['success_rate']:.3f}"
                    )
            runs[name] = played
            rates = ("success_rate", "caught_rate", "time_limit_rate")
            print(name, {sp: {k: round(played[sp][k], 3) for k in rates} for sp in ("train", "test")})
    payload = {
        "command": "python scripts/pacman_outcomes.py --work-dir DIR --out "
        "benchmarks/results/pacman_outcomes.json",
        "runs": runs,
        "skipped (no checkpoint left)": skipped,
        "wall_s": round(time.time() - start, 1),
    }
    text = json.dumps(payload, indent=2) + "\n"
    if options.out is None:
        print(text)
    else:
        with atomic_path(options.out) as tmp:
            Path(tmp).write_text(text)


if __name__ == "__main__":
    main()
