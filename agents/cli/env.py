"""``softarm`` subcommands of the env suite: demo, shapes, collect, bench."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def positive_int_list(text: str) -> tuple[int, ...]:
    """``"1,2,4"`` -> ``(1, 2, 4)``; an argparse type (its ``ValueError`` is the usage error)."""
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive integers, got {text!r}"
        ) from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def cmd_demo(args: argparse.Namespace) -> int:
    """An episode on each task with the target's own constant action, as GIFs."""
    from soft_shape_envs.demo import demo_episodes

    for target, error_m, path in demo_episodes(Path(args.out), args.steps, args.seed):
        print(f"{target}: final tracking error {error_m * 100:.2f} cm -> {path}")
    return 0


def cmd_shapes(args: argparse.Namespace) -> int:
    """Regenerate the letter references by the shooting method (and their figure)."""
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.provenance import atomic_write_text
    from soft_shape_envs.shapes import dumps, generate_letters

    document = generate_letters(RodConfig(), args.bound, n_starts=args.starts)
    atomic_write_text(Path(args.out), dumps(document))
    for name, entry in document["letters"].items():
        torque = max(map(abs, entry["torque_densities_n_m_per_m"]))
        residual_cm = entry["mean_residual_tracking_points_m"] * 100
        print(
            f"{name}: max |torque| {torque:.0f} N*m/m, mean residual to the letter "
            f"{residual_cm:.2f} cm (tracking points)"
        )
    if args.figure:
        from soft_shape_envs.render import plot_letters

        plot_letters(document, Path(args.figure))
        print(f"figure -> {args.figure}")
    return 0


def add_executor_options(parser: argparse.ArgumentParser) -> None:
    """``--executor {process,ray}`` and ``--ray-address`` (see soft_shape_envs.executors)."""
    parser.add_argument(
        "--executor",
        choices=["process", "ray"],
        default="process",
        help="where the independent jobs run: a local process pool (default) or Ray "
        "(pip install 'soft-shape-envs[ray]')",
    )
    parser.add_argument(
        "--ray-address",
        help="an existing Ray cluster ('auto', 'ray://HOST:10001'); default: a local Ray",
    )


def cmd_collect(args: argparse.Namespace) -> int:
    """Simulate an identification dataset (resumes an interrupted one)."""
    from soft_shape_envs.collect import CollectionProtocol, collect
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.executors import make_executor

    config = RodConfig(n_elements=args.n_elements)
    protocol = CollectionProtocol(
        kind=args.protocol,
        amplitude_n_m_per_m=args.amplitude,
        duration_s=args.duration,
        n_train=args.n_train,
        n_val=args.n_val,
    )
    start = time.perf_counter()
    executor = make_executor(args.executor, ray_address=args.ray_address)
    try:
        collect(
            Path(args.out),
            config,
            protocol,
            seed=args.seed,
            max_torque_density=args.max_torque_density,
            executor=executor,
            progress=True,
            arms_per_worker=args.arms_per_worker,
        )
    finally:
        executor.shutdown(cancel_futures=True)
    print(f"dataset -> {args.out} ({time.perf_counter() - start:.1f} s)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """Print a benchmark table (and write its rows as JSON with --json)."""
    from soft_shape_envs.provenance import write_json

    document: dict[str, Any]
    if args.what == "env":
        from soft_shape_envs.bench import bench_env, format_env_table

        rows = bench_env(args.elements or (20, 50, 100), repeats=args.repeats)
        print(format_env_table(rows))
        document = {"bench": "env", "rows": rows}
    elif args.what == "vector" and args.threads:
        from soft_shape_envs.bench import bench_threads, format_threads_table

        rows_threads = bench_threads(
            args.threads,
            num_envs=args.num_envs or (16, 64),
            element_counts=args.elements or (20, 50),
            repeats=args.repeats,
        )
        print(format_threads_table(rows_threads))
        document = {"bench": "vector_threads", "rows": rows_threads}
    elif args.what == "vector":
        from soft_shape_envs.bench import bench_vector, format_vector_table

        rows_vector = bench_vector(
            num_envs=args.num_envs or (1, 4, 16, 64),
            element_counts=args.elements or (20, 50),
            repeats=args.repeats,
        )
        print(format_vector_table(rows_vector))
        document = {"bench": "vector", "rows": rows_vector}
    elif args.what == "compile":
        from soft_shape_envs.bench import bench_compile, format_compile_table

        rows_compile = bench_compile()
        print(format_compile_table(rows_compile))
        document = {"bench": "compile", "rows": rows_compile}
    elif args.what == "mpc":
        from agents.experiments.bench import bench_mpc, format_mpc_table

        if not args.model:
            raise ValueError("softarm bench mpc needs --model MODEL")
        solvers = args.mpc_solver.split(",") if args.mpc_solver else ["osqp", "proxsuite"]
        document = bench_mpc(
            Path(args.model),
            solvers,
            steps=args.steps,
            n_elements=args.n_elements,
            adaptive=args.adaptive,
        )
        print(format_mpc_table(document))
    elif args.what == "control":
        from agents.experiments.bench import bench_control, format_control_table
        from agents.registry import AgentChoice

        if not args.agent:
            raise ValueError("softarm bench control needs --agent NAME[=SOURCE] (repeatable)")
        chosen = [AgentChoice.parse(text) for text in args.agent]
        document = bench_control(
            [(c.name, c.source) for c in chosen],
            task=args.task,
            episodes=args.episodes,
            n_elements=args.n_elements,
        )
        print(format_control_table(document))
    else:
        from agents.experiments.bench import bench_koopman, format_koopman_table

        if not args.model:
            raise ValueError("softarm bench koopman needs --model MODEL")
        document = bench_koopman(Path(args.model), repeats=args.repeats)
        print(format_koopman_table(document))
    if args.json:
        write_json(Path(args.json), document)
    return 0


def register(sub: Any) -> None:
    """Add demo, shapes, collect and bench to the ``softarm`` parser."""
    demo = sub.add_parser("demo", help="an episode on each letter task, written as GIFs")
    demo.add_argument("--out", default="results/demo")
    demo.add_argument("--steps", type=int, default=200)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=cmd_demo)

    shapes = sub.add_parser("shapes", help="regenerate the C/S/U references (shooting method)")
    shapes.add_argument("--out", default="soft_shape_envs/data/letters.json")
    shapes.add_argument("--bound", type=float, default=600.0, help="torque bound [N*m/m]")
    shapes.add_argument("--starts", type=int, default=8)
    shapes.add_argument("--figure", default="results/letters.png")
    shapes.set_defaults(func=cmd_shapes)

    coll = sub.add_parser("collect", help="simulate identification trajectories")
    coll.add_argument("--out", required=True)
    coll.add_argument("--seed", type=int, default=0)
    coll.add_argument("--protocol", choices=["step", "piecewise"], default="step")
    coll.add_argument("--amplitude", type=float, default=40.0, help="torque amplitude [N*m/m]")
    coll.add_argument("--duration", type=float, default=20.0, help="per trajectory [s]")
    coll.add_argument("--n-train", type=int, default=30)
    coll.add_argument("--n-val", type=int, default=6)
    coll.add_argument("--n-elements", type=int, default=50)
    coll.add_argument("--max-torque-density", type=float, default=1000.0)
    add_executor_options(coll)
    coll.add_argument(
        "--arms-per-worker",
        type=int,
        default=1,
        help="trajectories simulated together in one native vector env per job",
    )
    coll.set_defaults(func=cmd_collect)

    bench = sub.add_parser("bench", help="benchmarks that print tables")
    bench.add_argument("what", choices=["env", "vector", "compile", "koopman", "mpc", "control"])
    bench.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="NAME[=SOURCE]",
        help="(control) a registered agent with its model file or run folder, repeatable; "
        "the first is the baseline",
    )
    bench.add_argument("--task", default="heldout", help="(control) the task (default heldout)")
    bench.add_argument("--episodes", type=int, default=5, help="(control) episodes per agent")
    bench.add_argument("--model", help="(koopman, mpc) a fitted model file")
    bench.add_argument(
        "--mpc-solver",
        help="(mpc) comma-separated QP solvers to compare, the first the baseline "
        "(default osqp,proxsuite)",
    )
    bench.add_argument("--steps", type=int, default=100, help="(mpc) control steps per task")
    bench.add_argument("--n-elements", type=int, help="(mpc, control) rod elements (default 50)")
    bench.add_argument("--adaptive", action="store_true", help="(mpc) the model's adaptive agent")
    bench.add_argument("--repeats", type=int, default=7)
    bench.add_argument("--json", help="also write the rows as JSON")
    bench.add_argument(
        "--threads",
        type=positive_int_list,
        help="(vector) physics thread counts to compare, e.g. 1,2,4: the native vector env "
        "and its physics on each, with speed-up and parallel efficiency over the first",
    )
    bench.add_argument("--num-envs", type=positive_int_list, help="(vector) arms K, e.g. 16,64")
    bench.add_argument(
        "--elements", type=positive_int_list, help="(env, vector) element counts, e.g. 20,50"
    )
    bench.set_defaults(func=cmd_bench)
