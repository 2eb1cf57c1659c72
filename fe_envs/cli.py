"""The ``fe-envs`` command: the quickstart, multi-function datasets, and the shipped encoders' recipes."""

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


class _DefaultsHelp(argparse.HelpFormatter):
    """Help that states each option's default, where it has one worth stating."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        unstated = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if unstated or "(default" in text or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fe-envs`` command."""
    positive_int, count = _number(int, 1, False), _number(int, 0, False)
    defaults = _DefaultsHelp
    parser = argparse.ArgumentParser(
        prog="fe-envs",
        description="Zero-shot RL with function encoders: train a function encoder and see what it buys "
        "(quickstart), write multi-function datasets of an environment family (collect), or retrain a "
        "shipped encoder with its recipe (train-encoder). `fe-envs COMMAND --help` for each.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    threads_help = "torch threads (0: torch's default, every core; one is fastest on a shared CPU)"
    quick = commands.add_parser(
        "quickstart", help="train a function encoder on a built-in family", formatter_class=defaults
    )
    quick.add_argument("--steps", type=positive_int, default=1000, help="gradient steps per model")
    quick.add_argument("--seed", type=count, default=0, help="seeds the data and the networks")
    quick.add_argument("--threads", type=count, default=1, help=threads_help)
    gather = commands.add_parser(
        "collect", help="write a multi-function dataset (.npz)", formatter_class=defaults
    )
    gather.add_argument("env_id", help="e.g. fe/HalfCheetahHiP-v0")
    gather.add_argument("--out", required=True, help="the .npz file to write")
    gather.add_argument("--functions", type=positive_int, default=200, help="F, functions (tasks)")
    gather.add_argument("--points", type=positive_int, default=5000, help="D, inputs per function")
    gather.add_argument(
        "--ood-functions", type=count, default=0, help="extra functions from the -OOD variant"
    )
    gather.add_argument(
        "--test-fraction", type=_fraction, default=0.5, help="share of the functions held out as the test set"
    )
    gather.add_argument("--seed", type=count, default=0, help="seeds the tasks and the inputs")
    gather.add_argument(
        "--ray",
        action="store_true",
        help="collect on Ray (local, or the cluster in RAY_ADDRESS) with per-function seeds: the same "
        "dataset for every --num-workers, not the same as without --ray (needs fe-envs[ray])",
    )
    gather.add_argument(
        "--num-workers", type=positive_int, default=None, help="with --ray: K workers (default: every CPU)"
    )
    trainer = commands.add_parser(
        "train-encoder", help="train an encoder with a shipped encoder's recipe", formatter_class=defaults
    )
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
    trainer.add_argument("--seed", type=count, default=0, help="seeds the data and the network")
    trainer.add_argument(
        "--scale", type=_number(float, 0.0, True), default=1.0, help="multiplies steps and functions"
    )
    trainer.add_argument("--threads", type=count, default=1, help=threads_help)
    args = parser.parse_args(argv)
    try:
        # SIGTERM raises like Ctrl-C, so interrupted runs release their locks and remove temporary files.
        with sigterm_raises():
            _run(args)
    # OSError: a file the command cannot read or write (a full disk, a file-size limit, a permission);
    # its message names the path.
    except (ValueError, OSError, OutputLockedError, CollectWorkerError) as error:
        print(f"fe-envs {args.command}: error: {error}", file=sys.stderr)
        return 1
    return 0


def _check_env_id(env_id: str) -> None:
    # Before gym.make: a typo or a foreign id is one line naming the choices, not gymnasium's traceback.
    from fe_envs.catalog import family_of

    family_of(env_id)


def _run(args: argparse.Namespace) -> None:
    if args.command == "quickstart":
        import torch

        from fe_envs.quickstart import main as quickstart

        quickstart(n_steps=args.steps, seed=args.seed, threads=args.threads or torch.get_num_threads())
    elif args.command == "collect":
        _check_env_id(args.env_id)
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
        _check_env_id(args.env_id)
        if not args.replace_shipped:
            check_writable_dir(args.out_dir)
        import torch

        from fe_envs.train_encoder import main as train_encoder
        from fe_envs.wrappers.pretrained import ENCODER_DIR

        out_dir = os.path.normpath(ENCODER_DIR) if args.replace_shipped else args.out_dir
        if args.threads:
            torch.set_num_threads(args.threads)
        train_encoder(args.env_id, out_dir, args.seed, args.scale, replace_shipped=args.replace_shipped)


if __name__ == "__main__":
    raise SystemExit(main())
