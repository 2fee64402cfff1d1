"""``softarm`` subcommands of the Koopman pipeline: fit, validate, evaluate, reproduce."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from agents.cli.choices import (
    add_action_seeds_option,
    parse_agent_name,
    parse_run_seeds,
    parse_tasks,
)
from agents.koopman.lifts import LIFTS
from agents.registry import AGENTS
from soft_shape_envs.tasks import get_task, task_names


def add_mpc_solver_option(parser: argparse.ArgumentParser) -> None:
    """``--mpc-solver NAME``: the QP solver of the MPC agents a command runs."""
    from agents.mpc.qp import QP_SOLVERS

    parser.add_argument(
        "--mpc-solver",
        default=None,
        metavar="NAME",
        help=f"QP solver of the MPC agents: {', '.join(QP_SOLVERS)} (registered; "
        "plugins may add more) or an installed qpsolvers backend; default osqp",
    )


def mpc_solver(args: argparse.Namespace) -> str | None:
    """The ``--mpc-solver`` value, checked (``ValueError`` naming the known solvers)."""
    from agents.mpc.qp import check_solver_name

    name: str | None = getattr(args, "mpc_solver", None)
    return None if name is None else check_solver_name(name)


def cmd_fit(args: argparse.Namespace) -> int:
    """Fit a Koopman model of the named lift and save it."""
    from agents.identification import fit_model

    start = time.perf_counter()
    model = fit_model([Path(d) for d in args.data], args.lift, args.delays, args.ridge)
    trajectories = model.metadata["dataset"]["n_train"]
    model.save(Path(args.out))
    eigen = model.metadata.get("spectral_radius", float("nan"))
    print(
        f"fitted {model.n_features}-dim {args.lift} model on {trajectories} trajectories in "
        f"{time.perf_counter() - start:.2f} s; spectral radius of A {eigen:.6f} -> {args.out}"
    )
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Print (and optionally write) the open-loop validation error of a model."""
    from agents.koopman.edmd import KoopmanModel
    from agents.koopman.validation import plot_validation, validate
    from soft_shape_envs.dataset import load_split
    from soft_shape_envs.provenance import write_json

    model = KoopmanModel.load(Path(args.model))
    report = validate(model, load_split(Path(args.data), "val"))
    report["model"] = str(args.model)
    report["data"] = str(args.data)
    if args.json:
        write_json(Path(args.json), report)
    if args.figure:
        plot_validation(report, Path(args.figure))
    print(
        f"Eq. 11 mean RMSE over {report['n_trajectories']} validation trajectories: "
        f"min {report['min_mean_rmse_m']:.3e} m, max {report['max_mean_rmse_m']:.3e} m "
        f"(paper: 6.78e-04 / 3.50e-03); at the 25-step horizon "
        f"{report['horizon_rmse_m']:.3e} m; per point [mm] "
        + " ".join(f"{v:.2f}" for v in report["point_rmse_mm"])
    )
    return 0


def tip_target(args: argparse.Namespace) -> list[float] | None:
    """``--tip-target x,y,z`` [m] (None if not given)."""
    return [float(v) for v in args.tip_target.split(",")] if args.tip_target else None


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Evaluate a registered agent on a task and print one summary line (with
    ``--benchmark``: write its result files and print their paths)."""
    from agents.experiments.evaluate import (
        evaluate_agent,
        format_summary,
        parse_env_overrides,
        parse_target,
    )
    from soft_shape_envs.provenance import write_json

    if args.benchmark:
        return _benchmark(args)
    if args.tasks is not None:
        raise ValueError("--tasks goes with --benchmark; evaluate one task with --target")
    if len(args.model or []) > 1:
        raise ValueError(f"--model takes one file or folder without --benchmark, got {args.model}")
    document = evaluate_agent(
        args.agent,
        parse_target(args.target or "tip"),
        model=args.model[0] if args.model else None,
        tip_target=tip_target(args),
        episodes=args.episodes,
        seed=args.seed,
        n_elements=args.n_elements,
        max_steps=args.max_steps,
        task=args.target or "tip",
        env_kwargs=parse_env_overrides(args.env),
        mpc_solver=mpc_solver(args),
    )
    if args.json:
        write_json(Path(args.json), document)
    print(format_summary(document))
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    """``softarm evaluate --benchmark OUT``: one result file per task and run."""
    from agents.experiments.benchmark import run_benchmark
    from agents.experiments.evaluate import env_arguments, parse_env_overrides
    from agents.registry import AgentChoice

    if args.target is not None or args.json:
        raise ValueError(
            "--benchmark evaluates the tasks of --tasks into OUT, not --target / --json"
        )
    env_kwargs = env_arguments(
        tip_target(args), args.n_elements, args.max_steps, parse_env_overrides(args.env)
    )
    sources = [Path(m) for m in args.model] if args.model else [None]
    paths = run_benchmark(
        Path(args.benchmark),
        [AgentChoice(args.agent, source) for source in sources],
        tasks=parse_tasks(args.tasks) if args.tasks else None,
        seeds=[args.seed + i for i in range(args.episodes)],
        env_kwargs=env_kwargs,
        action_seeds=range(args.action_seeds),
        mpc_solver=mpc_solver(args),
        run_seeds=args.run_seeds,
        progress=True,
    )
    for path in paths:
        print(path)
    print(f"{len(paths)} result files -> {args.benchmark}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run the paper's pipeline end to end, printing its progress."""
    from agents.experiments.reproduce import ReproduceConfig, reproduce

    reproduce(
        Path(args.out),
        Path(args.data),
        Path(args.model),
        bench=not args.skip_bench,
        log=lambda line: print(line, flush=True),
        config=ReproduceConfig(mpc_solver=mpc_solver(args) or "osqp"),
    )
    print(f"report -> {Path(args.out) / 'reproduce.md'}")
    return 0


def register(sub: Any) -> None:
    """Add fit, validate, evaluate and reproduce to the ``softarm`` parser."""
    fit = sub.add_parser("fit", help="fit a Koopman model (EDMD) to a collected dataset")
    fit.add_argument("data", nargs="+", help="one or more dataset folders")
    fit.add_argument("--out", required=True)
    fit.add_argument(
        "--lift",
        default="paper",
        choices=list(LIFTS),
        help="; ".join(f"{name}: {lift.description}" for name, lift in LIFTS.items()),
    )
    fit.add_argument("--delays", type=int, default=1, help="output delays d of the lift")
    fit.add_argument("--ridge", type=float, default=0.0)
    fit.set_defaults(func=cmd_fit)

    val = sub.add_parser("validate", help="open-loop validation error (Eq. 11)")
    val.add_argument("model")
    val.add_argument("data")
    val.add_argument("--json")
    val.add_argument("--figure")
    val.set_defaults(func=cmd_validate)

    ev = sub.add_parser("evaluate", help="evaluate a registered agent on a task")
    ev.add_argument(
        "--agent",
        default="koopman-mpc",
        type=parse_agent_name,
        metavar="NAME[@LABEL]",
        help="a registered agent; with --benchmark, NAME@LABEL files its runs as a row of "
        "their own (e.g. sac@600k). Registered: "
        + "; ".join(f"{name}: {spec.description}" for name, spec in AGENTS.items()),
    )
    ev.add_argument(
        "--model",
        nargs="+",
        help="the agent's model file (Koopman-MPC) or RL run folder; with --benchmark "
        "any number of model files, or a folder of seed_<n> runs or a runs root",
    )
    ev.add_argument(
        "--target",
        help="a registered task (default tip; "
        + "; ".join(f"{name}: {get_task(name).description}" for name in task_names())
        + ") or PATH.npy of (5, 3) tracking points [m]",
    )
    ev.add_argument("--tip-target", help="x,y,z [m]")
    ev.add_argument("--episodes", type=int, default=1)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--n-elements", type=int)
    ev.add_argument("--max-steps", type=int, help="episode length (default 300)")
    ev.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any env argument, repeatable, e.g. --env youngs_modulus_pa=1.3e7 "
        "--env gravity=true --env tip_mass_kg=0.05 --env observation_noise_std=0.001 "
        "--env action_delay_steps=1 (values read as JSON where they parse)",
    )
    ev.add_argument("--json")
    ev.add_argument(
        "--benchmark",
        metavar="OUT",
        help="write the result files of the leaderboard's protocol instead: "
        "OUT/<agent>/<task>/<run>.json per task of --tasks and run of --model, for "
        "softarm leaderboard --results (docs/protocol.md)",
    )
    ev.add_argument(
        "--tasks",
        help="--benchmark's tasks, comma-separated (default: the leaderboard's, "
        "heldout included: its 20 held-out targets)",
    )
    ev.add_argument(
        "--run-seeds",
        type=parse_run_seeds,
        help="--benchmark: the training seeds of a run-folder agent (default: every seed)",
    )
    add_action_seeds_option(ev)
    add_mpc_solver_option(ev)
    ev.set_defaults(func=cmd_evaluate)

    rep = sub.add_parser("reproduce", help="the paper end to end: data, fit, validate, control")
    rep.add_argument("--out", default="results")
    rep.add_argument("--data", default="data/step_a40")
    rep.add_argument("--model", default="models/koopman.npz")
    rep.add_argument("--skip-bench", action="store_true")
    add_mpc_solver_option(rep)
    rep.set_defaults(func=cmd_reproduce)
