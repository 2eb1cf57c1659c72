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
    args = parser.parse_args(argv)
    if args.command == "quickstart":
        from fe_envs.quickstart import main as quickstart

        quickstart(n_steps=args.steps, seed=args.seed)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
