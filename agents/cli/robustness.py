"""``softarm robustness``: the agents x tasks x perturbations grid."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agents.cli.env import add_executor_options
from agents.cli.model import add_mpc_solver_option, mpc_solver


def cmd_robustness(args: argparse.Namespace) -> int:
    """Run (or resume) the robustness grid and print where its tables went."""
    from agents.experiments.robustness import PERTURBATIONS, AgentEntry, run_robustness
    from agents.koopman.edmd import KoopmanModel
    from agents.koopman.lifts import lift_of
    from soft_shape_envs.executors import make_executor

    agents: list[AgentEntry] = []
    for model_path in args.koopman_model:
        lift = lift_of(KoopmanModel.load(Path(model_path)))
        variants = (False,) if args.no_adaptive else (False, True)
        agents += [
            AgentEntry(lift.registry_name(a), str(model_path), mpc_solver=mpc_solver(args))
            for a in variants
        ]
    for spec in args.rl_root:
        from agents.rl.hyperparams import ALGORITHMS as RL_ALGORITHMS

        algo, sep, root = spec.partition("=")
        if not sep or not root or algo not in RL_ALGORITHMS:
            raise ValueError(
                f"--rl-root takes ALGO=DIR with ALGO one of {RL_ALGORITHMS} (for example "
                f"ppo=runs/ppo), got {spec!r}"
            )
        if not Path(root).is_dir():
            raise FileNotFoundError(f"--rl-root {algo}: no such folder {root}")
        agents.append(AgentEntry(algo, root, seed=args.rl_seed))
    agents += [AgentEntry("zero"), AgentEntry("random")]
    perturbations = PERTURBATIONS
    if args.perturbations:
        names = args.perturbations.split(",")
        unknown = sorted(set(names) - set(PERTURBATIONS))
        if unknown:
            raise ValueError(f"unknown perturbations {unknown}; known: {list(PERTURBATIONS)}")
        perturbations = {name: PERTURBATIONS[name] for name in names}
    env_kwargs: dict[str, Any] = {}
    if args.n_elements:
        env_kwargs["n_elements"] = args.n_elements

    def progress(done: int, total: int, eta_s: float) -> None:
        print(f"\rrobustness jobs: {done}/{total}  ETA {eta_s:6.0f} s", end="", file=sys.stderr)
        if done == total:
            print(file=sys.stderr)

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
            progress=progress,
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
    rob.add_argument(
        "--koopman-model",
        nargs="*",
        default=[],
        help="Koopman model files (each gets its fixed and adaptive rows)",
    )
    rob.add_argument("--no-adaptive", action="store_true", help="no adaptive Koopman rows")
    rob.add_argument(
        "--rl-root",
        action="append",
        default=[],
        metavar="ALGO=DIR",
        help="RL runs DIR/<task>/seed_<s>/ of a registered agent (ppo, sac, td3), "
        "trained on the nominal arm; repeatable",
    )
    rob.add_argument("--rl-seed", type=int, default=0, help="the RL runs' seed (default 0)")
    rob.add_argument("--heldout", type=int, help="held-out pool targets (default all 20)")
    rob.add_argument("--episodes", type=int, default=1, help="episodes per cell")
    rob.add_argument("--perturbations", help="comma-separated subset of the grid's names")
    rob.add_argument("--n-elements", type=int, help="rod elements (default 50)")
    add_executor_options(rob)
    add_mpc_solver_option(rob)
    rob.set_defaults(func=cmd_robustness)
