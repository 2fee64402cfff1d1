"""``softarm robustness``: the agents x tasks x perturbations grid."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.cli.choices import add_agent_options, agent_choices
from agents.cli.env import add_executor_options
from agents.cli.model import add_mpc_solver_option, mpc_solver


def cmd_robustness(args: argparse.Namespace) -> int:
    """Run (or resume) the robustness grid and print where its tables went."""
    from agents.experiments.robustness import (
        PERTURBATIONS,
        grid_entries,
        grid_tasks,
        run_robustness,
    )
    from soft_shape_envs.executors import make_executor

    solver = mpc_solver(args)  # an unknown solver name fails before anything else
    perturbations = PERTURBATIONS
    if args.perturbations:
        names = args.perturbations.split(",")
        unknown = sorted(set(names) - set(PERTURBATIONS))
        if unknown:
            raise ValueError(f"unknown perturbations {unknown}; known: {list(PERTURBATIONS)}")
        perturbations = {name: PERTURBATIONS[name] for name in names}
    agents = grid_entries(
        agent_choices(args), list(grid_tasks(args.heldout)), args.run_seeds, solver
    )
    env_kwargs: dict[str, Any] = {}
    if args.n_elements:
        env_kwargs["n_elements"] = args.n_elements
    if args.max_steps:
        env_kwargs["max_episode_steps"] = args.max_steps
    executor = make_executor(args.executor, ray_address=args.ray_address)
    try:
        document = run_robustness(
            Path(args.out),
            agents,
            perturbations=perturbations,
            n_heldout=args.heldout,
            episodes=args.episodes,
            env_kwargs=env_kwargs,
            executor=executor,
            progress=True,
        )
    finally:
        executor.shutdown(cancel_futures=True)
    print(f"{len(document['rows'])} cells -> {Path(args.out) / 'robustness.md'}")
    return 0


def register(sub: Any) -> None:
    """Add robustness to the ``softarm`` parser."""
    rob = sub.add_parser(
        "robustness", help="agents x tasks x perturbed arms (stiffness, gravity, payload, ...)"
    )
    rob.add_argument("--out", default="results/robustness")
    add_agent_options(rob, rl_root=None)
    rob.add_argument("--heldout", type=int, help="held-out pool targets (default all 20)")
    rob.add_argument("--episodes", type=int, default=1, help="episodes per cell")
    rob.add_argument("--perturbations", help="comma-separated subset of the grid's names")
    rob.add_argument("--n-elements", type=int, help="rod elements (default 50)")
    rob.add_argument("--max-steps", type=int, help="episode length (default 300)")
    add_executor_options(rob)
    add_mpc_solver_option(rob)
    rob.set_defaults(func=cmd_robustness)
