"""The ``fe-envs`` command."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fe-envs`` command."""
    parser = argparse.ArgumentParser(prog="fe-envs", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    quick = commands.add_parser("quickstart", help="train a function encoder on a built-in family")
    quick.add_argument("--steps", type=int, default=1000, help="gradient steps per model")
    quick.add_argument("--seed", type=int, default=0)
    gather = commands.add_parser("collect", help="write a multi-function dataset (.npz)")
    gather.add_argument("env_id", help="e.g. fe/HalfCheetahHiP-v0")
    gather.add_argument("--out", required=True, help="the .npz file to write")
    gather.add_argument("--functions", type=int, default=200, help="F, functions (tasks)")
    gather.add_argument("--points", type=int, default=5000, help="D, inputs per function")
    gather.add_argument("--ood-functions", type=int, default=0, help="extra functions from the -OOD variant")
    gather.add_argument("--test-fraction", type=float, default=0.5)
    gather.add_argument("--seed", type=int, default=0)
    trainer = commands.add_parser("train-encoder", help="train the encoder shipped for an environment")
    trainer.add_argument("env_id", help="e.g. fe/HalfCheetahHiP-v0")
    trainer.add_argument("--out-dir", default=None, help="default: the package's assets/encoders")
    trainer.add_argument("--seed", type=int, default=0)
    trainer.add_argument("--scale", type=float, default=1.0, help="multiplies steps and functions")
    args = parser.parse_args(argv)
    if args.command == "quickstart":
        from fe_envs.quickstart import main as quickstart

        quickstart(n_steps=args.steps, seed=args.seed)
    elif args.command == "collect":
        from fe_envs.collect import collect

        data = collect(
            args.env_id,
            args.functions,
            args.points,
            args.out,
            test_fraction=args.test_fraction,
            n_ood_functions=args.ood_functions,
            seed=args.seed,
        )
        shapes = ", ".join(f"{k} {v.shape}" for k, v in data.items() if v.ndim)
        print(f"wrote {args.out}: {shapes}")
    elif args.command == "train-encoder":
        from fe_envs.train_encoder import main as train_encoder

        train_encoder(args.env_id, args.out_dir, args.seed, args.scale)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
