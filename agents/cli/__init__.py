"""``softarm``: the suite's command line, thin argparse shims over the library.

Subcommands: demo, shapes, collect, bench (``agents.cli.env``); fit, validate,
evaluate, reproduce (``agents.cli.model``); train, train-ppo, tune, leaderboard,
board-page, export-policy (``agents.cli.rl``); robustness (``agents.cli.robustness``);
limit (``agents.cli.limit``); export-minari, distill (``agents.cli.data``).
Each only parses its arguments, calls a library function and prints; heavy imports
happen inside the command so ``softarm --help`` is instant.

``softarm --plugin MODULE COMMAND ...`` (repeatable, before the subcommand) imports
``MODULE`` first, after every installed plugin's entry point
(``soft_shape_envs.plugins``), so what the plugins register is a valid choice of
every command.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from agents.cli import data, env, limit, model, rl, robustness
from soft_shape_envs.plugins import PluginError, load_plugins


def build_parser() -> argparse.ArgumentParser:
    """The ``softarm`` parser; every subcommand's help lists the others."""
    parser = argparse.ArgumentParser(prog="softarm", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE (on the Python path) before anything else, repeatable; it "
        "registers tasks, lifts, agents or solvers (installed plugins' entry points in "
        "the group soft_shape_envs.plugins are always imported)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (env, model, rl, robustness, limit, data):
        module.register(sub)
    names = list(sub.choices)
    for name, subparser in sub.choices.items():
        others = ", ".join(n for n in names if n != name)
        subparser.epilog = f"other subcommands: {others} (softarm COMMAND --help)"
    parser.epilog = f"subcommands: {', '.join(names)}"
    return parser


def plugin_modules(argv: Sequence[str]) -> list[str]:
    """The ``--plugin MODULE`` / ``--plugin=MODULE`` values before the subcommand."""
    modules: list[str] = []
    tokens = list(argv)
    while tokens and tokens[0].startswith("-"):
        token = tokens.pop(0)
        if token == "--plugin" and tokens:
            modules.append(tokens.pop(0))
        elif token.startswith("--plugin="):
            modules.append(token.partition("=")[2])
    return modules


def main(argv: list[str] | None = None) -> int:
    """Run ``softarm``: load the plugins, then parse (the registries give the choices).

    A plugin that fails to import, a ``ValueError`` or a ``FileNotFoundError`` exits
    with status 2 and one line on stderr.
    """
    argv = sys.argv[1:] if argv is None else argv
    try:
        load_plugins(plugin_modules(argv))
    except PluginError as error:
        print(f"softarm: error: {error}", file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as error:
        print(f"softarm {args.command}: error: {error}", file=sys.stderr)
        return 2
