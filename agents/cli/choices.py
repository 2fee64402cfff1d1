"""The options that choose agents, shared by ``softarm leaderboard`` and ``softarm
robustness``: ``--agent NAME[=SOURCE]`` (repeatable; without it the default set of
:func:`agents.registry.default_choices`: the RL runs under ``--rl-root`` and the
baselines that need nothing), ``--koopman-model`` (each file's Koopman-MPC, either way),
``--run-seeds`` for the training seeds of run-folder agents
(``<rl-root>/<name>/<task>/seed_<n>/``, found by :func:`agents.registry.find_runs` for
both commands); ``--tasks`` and ``--action-seeds`` (a seeded baseline's runs) of the
leaderboard and ``softarm evaluate --benchmark``."""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.registry import AGENTS, AgentChoice, default_choices, get_agent_spec, koopman_choices
from soft_shape_envs.tasks import HELDOUT_TASK, task_names


def add_agent_options(parser: argparse.ArgumentParser, rl_root: str | None) -> None:
    """Add the agent options; ``rl_root`` is ``--rl-root``'s default (None: no RL runs
    unless it is given)."""
    names = ", ".join(f"{spec.name} ({spec.needs})" for spec in AGENTS.values())
    parser.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="NAME[=SOURCE]",
        help="a registered agent to rank, repeatable (default: the set below); SOURCE is "
        "its model file, or its run folder, a folder of seed_<n> runs, or a root of "
        "<name>/<task>/seed_<n> (default --rl-root). Registered: " + names,
    )
    parser.add_argument(
        "--koopman-model",
        nargs="+",
        default=[],
        help="fitted Koopman model(s) (.npz), each ranked with its lift's fixed and adaptive "
        "Koopman-MPC (with or without --agent)",
    )
    parser.add_argument(
        "--no-adaptive", action="store_true", help="--koopman-model: no adaptive Koopman-MPC"
    )
    parser.add_argument(
        "--rl-root",
        default=rl_root,
        help="holds <name>/<task>/seed_<n>/ run folders; the default set ranks every "
        "registered run-folder agent found there "
        + (f"(default {rl_root})" if rl_root else "(default: none, no RL runs)"),
    )
    parser.add_argument(
        "--run-seeds",
        type=parse_run_seeds,
        help="comma-separated training seeds of run-folder agents (default: every seed)",
    )


def add_action_seeds_option(parser: argparse.ArgumentParser) -> None:
    """``--action-seeds N``: a seeded baseline's (``random``) runs, its action seeds
    0 .. N - 1, for ``softarm leaderboard`` and ``softarm evaluate --benchmark`` alike."""
    parser.add_argument(
        "--action-seeds",
        type=_positive_count,
        default=5,
        metavar="N",
        help="runs of a seeded baseline (random): its action seeds 0 .. N-1, each a run "
        "seed_<n> of its row (default 5, as RL's training seeds)",
    )


def _positive_count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def parse_tasks(text: str) -> list[str]:
    """A comma-separated subset of the task table's names and ``heldout``."""
    names = (*task_names(), HELDOUT_TASK)
    tasks = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in tasks if t not in names]
    if bad or not tasks:
        raise ValueError(f"--tasks must be a comma-separated subset of {names}, got {text!r}")
    return tasks


def parse_run_seeds(text: str) -> list[int]:
    """``--run-seeds``: comma-separated non-negative integers."""
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items or not all(item.isdigit() for item in items):
        raise argparse.ArgumentTypeError(f"takes comma-separated seeds such as 0,1,2: {text!r}")
    return [int(item) for item in items]


def parse_agent_name(text: str) -> str:
    """``--agent NAME[@LABEL]`` of one agent: a registered name, or one with a label for
    a row of its own (``sac@600k``)."""
    try:
        get_agent_spec(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def agent_choices(args: argparse.Namespace) -> list[AgentChoice]:
    """The agents chosen by the options (each checked against what it needs).

    ``--koopman-model`` files add their Koopman-MPC (fixed and adaptive) to the chosen
    agents as to the default set.

    Raises:
        ValueError: an unregistered name, a source that does not fit, or ``--rl-root``
            in the old ``ALGO=DIR`` form.
    """
    if args.rl_root is not None and "=" in str(args.rl_root):
        algo, _, folder = str(args.rl_root).partition("=")
        raise ValueError(
            f"--rl-root takes a folder of <name>/<task>/seed_<n> runs; for one agent's "
            f"runs use --agent {algo}={folder}"
        )
    if not args.agent:
        return default_choices(args.koopman_model, args.rl_root, adaptive=not args.no_adaptive)
    choices = []
    for text in args.agent:
        choice = AgentChoice.parse(text)
        if choice.source is None and get_agent_spec(choice.name).needs == "run folder":
            if args.rl_root is None:
                raise ValueError(f"--agent {choice.name} needs its runs: NAME=DIR or --rl-root")
            choice = AgentChoice(choice.name, Path(args.rl_root))
        choice.check()
        choices.append(choice)
    return [*koopman_choices(args.koopman_model, adaptive=not args.no_adaptive), *choices]
