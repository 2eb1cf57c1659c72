"""The ``fe-envs`` command."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence

from fe_envs.atomic import OutputLockedError, check_writable_dir, check_writable_folder, sigterm_raises
from fe_envs.collect import CollectWorkerError

# Where `train-encoder` writes unless told otherwise: a folder in the current directory, like most
# training tools' outputs (visible, next to the user's work, never inside the installed package, which may
# be read-only and is replaced by the next upgrade).
DEFAULT_ENCODER_DIR = "encoders"


def _number(kind: Callable[[str], float], low: float, strict: bool) -> Callable[[str], float]:
    """An argparse type: ``kind`` (int or float), finite and >= ``low`` (> ``low`` when ``strict``)."""

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if not math.isfinite(value) or value < low or (strict and value == low):
            what = "an integer" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"must be {what} {'>' if strict else '>='} {low}, got {text!r}")
        return value

    return parse


def _fraction(text: str) -> float:
    value = _number(float, 0.0, False)(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fe-envs`` command."""
    positive_int, count = _number(int, 1, False), _number(int, 0, False)
    parser = argparse.ArgumentParser(prog="fe-envs", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    quick = commands.add_parser("quickstart", help="train a function encoder on a built-in family")
    quick.add_argument("--steps", type=positive_int, default=1000, help="gradient steps per model")
    quick.add_argument("--seed", type=count, default=0)
    gather = commands.add_parser("collect", help="write a multi-function dataset (.npz)")
    gather.add_argument("env_id", help="e.g. fe/HalfCheetahHiP-v0")
    gather.add_argument("--out", required=True, help="the .npz file to write")
    gather.add_argument("--functions", type=positive_int, default=200, help="F, functions (tasks)")
    gather.add_argument("--points", type=positive_int, default=5000, help="D, inputs per function")
    gather.add_argument(
        "--ood-functions", type=count, default=0, help="extra functions from the -OOD variant"
    )
    gather.add_argument("--test-fraction", type=_fraction, default=0.5)
    gather.add_argument("--seed", type=count, default=0)
    gather.add_argument(
        "--ray",
        action="store_true",
        help="collect on Ray (local, or the cluster in RAY_ADDRESS) with per-function seeds: the same "
        "dataset for every --num-workers, not the same as without --ray (needs fe-envs[ray])",
    )
    gather.add_argument(
        "--num-workers", type=positive_int, default=None, help="with --ray: K workers (default: every CPU)"
    )
    trainer = commands.add_parser("train-encoder", help="train an encoder with a shipped encoder's recipe")
    trainer.add_argument("env_id", help="e.g. fe/HalfCheetahHiP-v0")
    where = trainer.add_mutually_exclusive_group()
    where.add_argument(
        "--out",
        "--out-dir",
        dest="out_dir",
        metavar="DIR",
        default=DEFAULT_ENCODER_DIR,
        help=f"folder for <name>.pt and <name>.json (default: ./{DEFAULT_ENCODER_DIR})",
    )
    where.add_argument(
        "--replace-shipped",
        action="store_true",
        help="overwrite the encoder shipped inside the package (fe_envs/assets/encoders)",
    )
    trainer.add_argument("--seed", type=count, default=0)
    trainer.add_argument(
        "--scale", type=_number(float, 0.0, True), default=1.0, help="multiplies steps and functions"
    )
    args = parser.parse_args(argv)
    try:
        # SIGTERM raises like Ctrl-C, so interrupted runs release their locks and remove temporary files.
        with sigterm_raises():
            _run(args)
    except (ValueError, PermissionError, IsADirectoryError, OutputLockedError, CollectWorkerError) as error:
        print(f"fe-envs {args.command}: error: {error}", file=sys.stderr)
        return 1
    return 0


def _run(args: argparse.Namespace) -> None:
    if args.command == "quickstart":
        from fe_envs.quickstart import main as quickstart

        quickstart(n_steps=args.steps, seed=args.seed)
    elif args.command == "collect":
        if args.num_workers is not None and not args.ray:
            raise ValueError("--num-workers needs --ray")
        # Before the imports and the work: a bad output path fails in the first second.
        check_writable_folder(args.out)
        from fe_envs.collect import collect

        data = collect(
            args.env_id,
            args.functions,
            args.points,
            args.out,
            test_fraction=args.test_fraction,
            n_ood_functions=args.ood_functions,
            seed=args.seed,
            use_ray=args.ray,
            num_workers=args.num_workers,
        )
        shapes = ", ".join(f"{k} {v.shape}" for k, v in data.items() if v.ndim)
        print(f"wrote {args.out}: {shapes}")
    elif args.command == "train-encoder":
        if not args.replace_shipped:
            check_writable_dir(args.out_dir)
        from fe_envs.train_encoder import main as train_encoder
        from fe_envs.wrappers.pretrained import ENCODER_DIR

        out_dir = os.path.normpath(ENCODER_DIR) if args.replace_shipped else args.out_dir
        train_encoder(args.env_id, out_dir, args.seed, args.scale, replace_shipped=args.replace_shipped)


if __name__ == "__main__":
    raise SystemExit(main())
