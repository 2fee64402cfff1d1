"""``softarm limit``: the fastest admissible actuation to a task's target, by shooting."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any


def cmd_limit(args: argparse.Namespace) -> int:
    """Search (or resume) the fastest reach or hold of ``--target`` and print the result."""
    from agents.experiments.evaluate import parse_env_overrides
    from agents.experiments.limit import (
        LimitSettings,
        budget_table,
        find_limit,
        start_actions_from_agent,
        start_from_agent,
        steady_action,
        write_limit,
    )

    env_kwargs = parse_env_overrides(args.env)
    if args.n_elements:
        env_kwargs["n_elements"] = args.n_elements
    knots = {} if args.knots is None else {"knot_times_s": parse_knots(args.knots)}
    if args.offsets and args.start_agent is None:
        raise ValueError("--offsets searches around --start-agent's trajectory; name the agent")
    start = "steady" if args.start_agent is None else f"agent {args.start_agent} {args.start_model}"
    settings = LimitSettings(
        target=args.target,
        objective=args.objective,
        threshold_m=args.threshold,
        hold_s=args.hold,
        horizon_s=args.horizon,
        generations=args.generations,
        population=args.population,
        restarts=args.restarts,
        sigma0=args.sigma,
        start=start,
        env_kwargs=env_kwargs,
        offsets=args.offsets,
        **knots,
    )
    out = Path(args.out)
    start_knots: Callable[[], Any] | None = None
    start_actions: Callable[[], Any] | None = None
    if args.offsets:

        def actions_of_agent() -> Any:
            return start_actions_from_agent(settings, args.start_agent, args.start_model)

        start_actions = actions_of_agent
    elif args.start_agent is not None:

        def from_agent() -> Any:  # run only if a restart is still to search
            return start_from_agent(settings, args.start_agent, args.start_model)

        start_knots = from_agent

    result = find_limit(
        settings,
        out,
        steady_action(args.target, env_kwargs),
        show_progress=not args.no_progress,
        start_knots=start_knots,
        start_actions=start_actions,
    )
    json_path, figure_path = write_limit(result, out)
    shown = "no candidate arrived" if result.best_time_s is None else f"{result.best_time_s:.2f} s"
    print(
        f"{settings.target} {settings.objective} (error < {100 * settings.threshold_m:g} cm): "
        f"fastest found {shown} after {result.evaluations} rollouts "
        f"({result.wall_clock_s:.0f} s) -> {json_path}, {figure_path}"
    )
    for evaluations, best in budget_table(result.budget_curve):
        print(f"  after {evaluations:6d} rollouts: {'-' if best is None else f'{best:.2f} s'}")
    return 0


def parse_knots(text: str) -> tuple[float, ...]:
    """``--knots 0,0.1,0.2`` as knot times [s] (``ValueError`` naming the option)."""
    try:
        return tuple(float(value) for value in text.split(","))
    except ValueError:
        raise ValueError(f"--knots takes comma-separated times in s, got {text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    limit = sub.add_parser(
        "limit",
        help="fastest admissible actuation to a target (CMA-ES shooting through the physics)",
    )
    limit.add_argument("--target", default="tip", help="a registered task name")
    limit.add_argument("--objective", choices=["reach", "hold"], default="reach")
    limit.add_argument("--out", required=True, help="folder for restarts, limit.json, limit.png")
    limit.add_argument("--threshold", type=float, default=0.01, help="error threshold [m]")
    limit.add_argument("--hold", type=float, default=2.0, help="hold duration [s]")
    limit.add_argument("--horizon", type=float, default=3.0, help="latest arrival searched [s]")
    limit.add_argument("--generations", type=int, default=60, help="CMA-ES generations a restart")
    limit.add_argument("--population", type=int, default=16, help="candidates a generation")
    limit.add_argument("--restarts", type=int, default=3)
    limit.add_argument("--sigma", type=float, default=0.3, help="initial CMA-ES step size")
    limit.add_argument(
        "--knots", help="knot times of the control spline [s], comma-separated, from 0"
    )
    limit.add_argument(
        "--start-agent",
        help="start CMA-ES at this registered agent's closed-loop actions (fitted to the knots)",
    )
    limit.add_argument("--start-model", help="the start agent's model file")
    limit.add_argument(
        "--offsets",
        action="store_true",
        help="search spline offsets added to --start-agent's exact actions (CMA-ES starts at "
        "that trajectory, not at its fit to the knots)",
    )
    limit.add_argument("--n-elements", type=int)
    limit.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any env argument, repeatable, as softarm evaluate takes it (e.g. --env gravity=true)",
    )
    limit.add_argument("--no-progress", action="store_true")
    limit.set_defaults(func=cmd_limit)
