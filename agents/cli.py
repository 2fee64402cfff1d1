"""``softarm``: thin argparse shims over the package's functions.

Subcommands: demo, shapes, collect, fit, validate, evaluate, bench, reproduce.
Heavy imports happen inside each command so ``softarm --help`` is instant.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any


def _progress_printer(label: str) -> Any:
    def report(done: int, total: int, eta_s: float) -> None:
        print(f"\r{label}: {done}/{total}  ETA {eta_s:6.0f} s", end="", file=sys.stderr)
        if done == total:
            print(file=sys.stderr)

    return report


# -- demo ------------------------------------------------------------------------------


def cmd_demo(args: argparse.Namespace) -> int:
    """An episode on each task with the target's own constant action, as GIFs."""
    import imageio.v2 as imageio
    import numpy as np

    from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for target in ("C", "S", "U", "random"):
        env = SoftArmShapeEnv(target=target, render_mode="rgb_array", damping_model="uniform")
        env.reset(seed=args.seed)
        assert env.target.action is not None  # letters and random targets know theirs
        action = env.target.action.astype(np.float32)
        frames: list[Any] = [env.render()]
        for step in range(args.steps):
            _, _, terminated, _, info = env.step(action)
            if step % 5 == 4:
                frames.append(env.render())
            if terminated:
                break
        env.close()
        path = out / f"episode_{target}.gif"
        imageio.mimsave(path, frames, duration=0.05)
        print(f"{target}: final tracking error {info['tracking_error_m'] * 100:.2f} cm -> {path}")
    return 0


# -- shapes ----------------------------------------------------------------------------


def cmd_shapes(args: argparse.Namespace) -> int:
    """Regenerate the letter references by the shooting method (and their figure)."""
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.dataset import atomic_write_text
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


# -- collect ---------------------------------------------------------------------------


def cmd_collect(args: argparse.Namespace) -> int:
    from soft_shape_envs.collect import CollectionProtocol, collect
    from soft_shape_envs.config import RodConfig

    config = RodConfig(n_elements=args.n_elements)
    protocol = CollectionProtocol(
        kind=args.protocol,
        amplitude_n_m_per_m=args.amplitude,
        duration_s=args.duration,
        n_train=args.n_train,
        n_val=args.n_val,
    )
    start = time.perf_counter()
    collect(
        Path(args.out),
        config,
        protocol,
        seed=args.seed,
        max_torque_density=args.max_torque_density,
        progress=_progress_printer("collect"),
        arms_per_worker=args.arms_per_worker,
    )
    print(f"dataset -> {args.out} ({time.perf_counter() - start:.1f} s)")
    return 0


# -- bench -----------------------------------------------------------------------------


def cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "env":
        from soft_shape_envs.bench import bench_env, format_env_table

        rows = bench_env(repeats=args.repeats)
        print(format_env_table(rows))
        if args.json:
            from agents.commands import write_json

            write_json(Path(args.json), {"bench": "env", "rows": rows})
        return 0
    if args.what == "vector":
        from soft_shape_envs.bench import bench_vector, format_vector_table

        rows_vector = bench_vector(repeats=args.repeats)
        print(format_vector_table(rows_vector))
        if args.json:
            from agents.commands import write_json

            write_json(Path(args.json), {"bench": "vector", "rows": rows_vector})
        return 0
    if args.what == "compile":
        from soft_shape_envs.bench import bench_compile, format_compile_table

        rows_compile = bench_compile()
        print(format_compile_table(rows_compile))
        if args.json:
            from agents.commands import write_json

            write_json(Path(args.json), {"bench": "compile", "rows": rows_compile})
        return 0
    if args.what == "koopman":
        from agents.commands import cmd_bench_koopman

        if not args.model:
            raise ValueError("softarm bench koopman needs --model MODEL")
        return cmd_bench_koopman(args)
    raise SystemExit(f"unknown benchmark {args.what!r}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="softarm", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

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
    coll.add_argument(
        "--arms-per-worker",
        type=int,
        default=1,
        help="trajectories simulated together in one native vector env per job",
    )
    coll.set_defaults(func=cmd_collect)

    bench = sub.add_parser("bench", help="benchmarks that print tables")
    bench.add_argument("what", choices=["env", "vector", "compile", "koopman"])
    bench.add_argument("--model", help="(koopman) a fitted model file")
    bench.add_argument("--repeats", type=int, default=7)
    bench.add_argument("--json", help="also write the rows as JSON")
    bench.set_defaults(func=cmd_bench)

    _add_model_commands(sub)
    return parser


def _add_model_commands(sub: Any) -> None:
    """fit / validate / evaluate / reproduce (see agents.commands)."""
    from agents import commands

    commands.register(sub)
    from agents import ppo_commands

    ppo_commands.register(sub)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError) as error:
        print(f"softarm {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
