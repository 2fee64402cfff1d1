"""``softarm``: the suite's command line, thin argparse shims over the library.

Subcommands: demo, shapes, collect, bench (``agents.cli.env``); fit, validate,
evaluate, reproduce (``agents.cli.model``); train, train-ppo, tune, leaderboard (``agents.cli.rl``);
robustness (``agents.cli.robustness``); limit (``agents.cli.limit``).
Each only parses its arguments, calls a library function and prints; heavy imports
happen inside the command so ``softarm --help`` is instant.
"""

from __future__ import annotations

import argparse
import sys

from agents.cli import env, limit, model, rl, robustness


def build_parser() -> argparse.ArgumentParser:
    """The ``softarm`` parser; every subcommand's help lists the others."""
    parser = argparse.ArgumentParser(prog="softarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (env, model, rl, robustness, limit):
        module.register(sub)
    names = list(sub.choices)
    for name, subparser in sub.choices.items():
        others = ", ".join(n for n in names if n != name)
        subparser.epilog = f"other subcommands: {others} (softarm COMMAND --help)"
    parser.epilog = f"subcommands: {', '.join(names)}"
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``softarm``; a ``ValueError`` or ``FileNotFoundError`` exits with status 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as error:
        print(f"softarm {args.command}: error: {error}", file=sys.stderr)
        return 2
