"""``softarm export-minari`` (the identification data and controllers' episodes as
Minari datasets, ``agents.experiments.minari_export``) and ``softarm distill`` (a
policy distilled from an expert, ``agents.imitation``)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from agents.cli.model import add_mpc_solver_option
from agents.registry import AGENTS


def cmd_export_minari(args: argparse.Namespace) -> int:
    """Write one Minari dataset and print where it went and its size."""
    from agents.experiments import minari_export
    from agents.experiments.evaluate import parse_env_overrides

    if args.datasets_path:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(args.datasets_path).resolve())
    author = {"author": args.author, "author_email": args.author_email}
    if args.kind == "identification":
        if args.data is None:
            raise ValueError("export-minari identification needs --data (a softarm collect folder)")
        dataset = minari_export.export_identification(
            args.data,
            args.dataset_id,
            splits=args.splits.split(","),
            target=args.target or "tip",
            **author,
        )
    else:
        dataset = minari_export.export_controller(
            args.agent,
            args.dataset_id,
            args.episodes,
            model=args.model,
            seed=args.seed,
            target=args.target or "random",
            env_kwargs=parse_env_overrides(args.env),
            mpc_solver=args.mpc_solver,
            **author,
        )
    print(
        f"{args.dataset_id}: {dataset.total_episodes} episodes, {dataset.total_steps} steps -> "
        f"{dataset.storage.data_path}"
    )
    return 0


def cmd_distill(args: argparse.Namespace) -> int:
    """Distill an expert agent into an MLP by DAgger, print each iteration, save it."""
    import gymnasium as gym

    from agents.experiments.evaluate import parse_env_overrides
    from agents.imitation import DistillConfig, distill
    from agents.registry import make_agent
    from soft_shape_envs import ENV_ID

    env_kwargs = parse_env_overrides(args.env)
    probe = gym.make(ENV_ID, **env_kwargs)
    max_torque = float(probe.unwrapped.max_torque_density)  # type: ignore[attr-defined]
    probe.close()
    expert = make_agent(args.expert, args.model, max_torque, mpc_solver=args.mpc_solver)
    config = DistillConfig(
        episodes=args.episodes,
        iterations=args.iterations,
        hidden=tuple(int(v) for v in args.hidden.split(",")),
        epochs=args.epochs,
        seed=args.seed,
    )

    def report(iteration: int, record: dict[str, Any]) -> None:
        print(
            f"iteration {iteration} ({record['actor']} acting): rollout final error median "
            f"{record['rollout_final_error_m_median'] * 100:.2f} cm, "
            f"{record['expert_samples']} expert labels, {record['wall_clock_s']:.0f} s"
        )

    policy = distill(expert, config, env_kwargs=env_kwargs, on_iteration=report)
    policy.metadata.update({"expert": args.expert, "expert_model": args.model})
    policy.save(args.out)
    print(f"-> {args.out}")
    return 0


def register(sub: Any) -> None:
    """Add export-minari and distill to the ``softarm`` parser."""
    parser = sub.add_parser(
        "export-minari",
        help="write the identification data or a controller's episodes as a Minari dataset",
    )
    parser.add_argument(
        "kind",
        choices=["identification", "controller"],
        help="identification: a softarm collect folder replayed through the env; controller: "
        "closed-loop episodes of --agent",
    )
    parser.add_argument("--dataset-id", required=True, help="Minari id: namespace/name-vN")
    parser.add_argument("--data", help="identification: the softarm collect folder")
    parser.add_argument("--splits", default="train,val", help="identification: splits, in order")
    parser.add_argument(
        "--target",
        help="the env's task (identification: what the rewards score, default tip; "
        "controller: default random, the goal task's training split)",
    )
    parser.add_argument("--agent", choices=sorted(AGENTS), default="koopman-mpc-strain")
    parser.add_argument("--model", help="controller: the agent's model file or run folder")
    parser.add_argument("--episodes", type=int, default=100, help="controller: episodes")
    parser.add_argument("--seed", type=int, default=0, help="controller: first reset seed")
    parser.add_argument(
        "--env", action="append", default=[], metavar="KEY=VALUE", help="env arguments, repeatable"
    )
    parser.add_argument("--datasets-path", help="Minari's folder (default MINARI_DATASETS_PATH)")
    parser.add_argument("--author", default="soft-shape-envs", help="the dataset's author")
    parser.add_argument("--author-email", help="the dataset's contact")
    add_mpc_solver_option(parser)
    parser.set_defaults(func=cmd_export_minari)

    student = sub.add_parser(
        "distill", help="distill an expert (Koopman-MPC) into an MLP policy by DAgger"
    )
    from agents.imitation import DistillConfig  # numpy only: no torch until training

    defaults = DistillConfig()
    student.add_argument("--expert", choices=sorted(AGENTS), default="koopman-mpc-strain")
    student.add_argument("--model", help="the expert's model file or run folder")
    student.add_argument("--out", required=True, help="the student file (.npz)")
    student.add_argument(
        "--episodes", type=int, default=defaults.episodes, help="arms (episodes) per iteration"
    )
    student.add_argument(
        "--iterations",
        type=int,
        default=defaults.iterations,
        help="DAgger iterations after the expert's rollouts",
    )
    student.add_argument(
        "--hidden", default=",".join(map(str, defaults.hidden)), help="hidden layer widths"
    )
    student.add_argument(
        "--epochs", type=int, default=defaults.epochs, help="training passes per iteration"
    )
    student.add_argument("--seed", type=int, default=0, help="torch seed and first reset seed")
    student.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env arguments (default: target=random, its training split)",
    )
    add_mpc_solver_option(student)
    student.set_defaults(func=cmd_distill)
