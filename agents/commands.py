"""Model subcommands of ``softarm``: fit, validate, evaluate, bench koopman, reproduce.

Commands that run the arm import ``soft_shape_envs`` (and so PyElastica) inside the
command, never at module import: ``import agents`` stays simulator-free.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


def write_json(path: Path, document: dict[str, Any]) -> None:
    """Write ``document`` as JSON, atomically (temporary file, then rename)."""
    from soft_shape_envs.dataset import atomic_write_text

    atomic_write_text(Path(path), json.dumps(document, indent=2, default=float) + "\n")


LIFTS = ("paper", "strain")


def fit_model(
    data_dirs: list[Path], lift: str = "paper", delays: int = 1, ridge: float = 0.0
) -> Any:
    """EDMD fit of the named lift on the training splits of one or more datasets.

    ``"paper"``: z = [y_k, y_{k-1}, u_{k-1}, 1] on the 18 tracking-point coordinates.
    ``"strain"``: the same delay lift on y = [positions (18), segment strains (15)].
    """
    from agents.koopman.edmd import KoopmanModel
    from agents.koopman.lifting import DelayLift
    from agents.koopman.strain import N_STRAIN_MODEL_OUTPUTS, strain_training_data
    from soft_shape_envs.dataset import DatasetError, load_split, read_manifest

    if lift not in LIFTS:
        raise ValueError(f"unknown lift {lift!r}; available: {LIFTS}")
    manifests = [read_manifest(Path(d)) for d in data_dirs]
    rods = {json.dumps(m["rod_config"], sort_keys=True) for m in manifests}
    scales = {m["max_torque_density_n_m_per_m"] for m in manifests}
    if len(rods) > 1 or len(scales) > 1:
        raise DatasetError("datasets to fit together must share the rod config and action scale")
    trajectories = [t for d in data_dirs for t in load_split(Path(d), "train")]
    n_outputs = 18 if lift == "paper" else N_STRAIN_MODEL_OUTPUTS
    data = trajectories if lift == "paper" else strain_training_data(trajectories)
    model = KoopmanModel(DelayLift(n_outputs=n_outputs, n_inputs=10, delays=delays))
    model.fit(
        data,
        ridge=ridge,
        max_torque_density=float(scales.pop()),
        dataset_info={
            "paths": [str(d) for d in data_dirs],
            "protocols": [m["protocol"] for m in manifests],
            "seeds": [m["seed"] for m in manifests],
            "rod_config": manifests[0]["rod_config"],
            "n_train": len(trajectories),
            "samples": int(sum(t.n_steps for t in trajectories)),
        },
    )
    model.metadata["lift"] = lift
    return model


def cmd_fit(args: argparse.Namespace) -> int:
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
    from agents.koopman.edmd import KoopmanModel
    from agents.koopman.validation import plot_validation, validate
    from soft_shape_envs.dataset import load_split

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


def _parse_target(text: str) -> Any:
    if text in ("tip", "C", "S", "U", "random"):
        return text
    path = Path(text)
    if path.suffix != ".npy":
        raise ValueError(f"--target must be tip, C, S, U, random or a (5, 3) .npy file: {text}")
    points = np.load(path, allow_pickle=False)
    if points.shape != (5, 3):
        raise ValueError(f"{path}: target points must have shape (5, 3), got {points.shape}")
    return points


def make_agent(name: str, model: str | None, max_torque_density: float, **settings: Any) -> Any:
    """Build a named predictor for the env's action scale."""
    if name == "koopman-mpc":
        from agents.mpc.agent import KoopmanMPCAgent

        if model is None:
            raise ValueError("--model is required for --agent koopman-mpc")
        return KoopmanMPCAgent.load(model, max_torque_density=max_torque_density, **settings)
    if name == "zero":
        from agents.evaluation import ConstantAgent

        return ConstantAgent(np.zeros(10, np.float32))
    raise ValueError(f"unknown agent {name!r}; available: koopman-mpc, zero")


def cmd_evaluate(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from agents.evaluation import evaluate, summarise

    kwargs: dict[str, Any] = {"target": _parse_target(args.target)}
    if args.tip_target:
        kwargs["tip_target"] = tuple(float(v) for v in args.tip_target.split(","))
    if args.n_elements:
        kwargs["n_elements"] = args.n_elements
    if args.max_steps:
        kwargs["max_episode_steps"] = args.max_steps
    env = gym.make("SoftArmShape-v0", **kwargs)
    agent = make_agent(args.agent, args.model, env.unwrapped.max_torque_density)  # type: ignore[attr-defined]
    records = evaluate(agent, env, seeds=[args.seed + i for i in range(args.episodes)])
    summary = summarise(records)
    stats = getattr(agent, "stats", None)
    if stats is not None:
        summary["solve_ms_median"] = stats["solve_ms_median"]
        summary["solve_ms_p95"] = stats["solve_ms_p95"]
        summary["solver_failures"] = stats["failures"]
    document = {
        "agent": args.agent,
        "task": args.target,
        "model": args.model,
        "env_kwargs": {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in kwargs.items()
        },
        **summary,
        "episodes_detail": [r.to_dict() for r in records],
    }
    if args.json:
        write_json(Path(args.json), document)
    t1 = summary["time_to_1cm_s"]
    print(
        f"{args.agent} on {args.target}: final error {summary['final_error_m'] * 100:.3f} cm "
        f"(+- {summary['final_error_m_std'] * 100:.3f}), at 0.5 s "
        f"{summary['error_at_0p5s_m'] * 100:.2f} cm, time to 1 cm "
        f"{'never' if t1 is None else f'{t1:.2f} s'}, success {summary['success_rate']:.2f}"
        + (
            f", solve {summary['solve_ms_median']:.2f} ms median / "
            f"{summary['solve_ms_p95']:.2f} ms p95"
            if "solve_ms_median" in summary
            else ""
        )
    )
    return 0


def cmd_bench_koopman(args: argparse.Namespace) -> int:
    from agents.koopman.bench import time_koopman_steps
    from agents.koopman.edmd import KoopmanModel
    from soft_shape_envs.bench import time_physics_substeps
    from soft_shape_envs.config import RodConfig

    model = KoopmanModel.load(Path(args.model))
    config = RodConfig.from_dict(model.metadata["dataset"]["rod_config"])
    rows = []

    def stats(times: list[float]) -> tuple[float, float]:
        values = np.array(times)
        return float(np.median(values)), float(values.max() - values.min())

    lines = [
        "Table II (paper: N physics substeps of dt = 1e-4 s vs N Koopman steps of Ts = 0.01 s)",
        "| steps | physics median (spread) | Koopman median (spread) | ratio |",
        "|---:|---:|---:|---:|",
    ]
    for n in (1, 10, 100, 1_000, 10_000, 100_000):
        repeats = args.repeats if n <= 10_000 else 3
        phys = stats(time_physics_substeps(config, n, repeats))
        koop = stats(time_koopman_steps(model, n, args.repeats))
        rows.append({"table": "II", "steps": n, "physics_s": phys[0], "koopman_s": koop[0]})
        lines.append(
            f"| {n} | {_fmt(phys[0])} ({_fmt(phys[1])}) | {_fmt(koop[0])} ({_fmt(koop[1])}) "
            f"| {phys[0] / koop[0]:.0f}x |"
        )
    lines += [
        "",
        "Equal simulated time (N Koopman steps = 100 N physics substeps)",
        "| simulated time | physics median (spread) | Koopman median (spread) | ratio |",
        "|---:|---:|---:|---:|",
    ]
    substeps = config.substeps_per_control
    for n in (1, 10, 100, 1_000):
        repeats = args.repeats if n <= 100 else 3
        phys = stats(time_physics_substeps(config, n * substeps, repeats))
        koop = stats(time_koopman_steps(model, n, args.repeats))
        rows.append({"table": "equal_time", "steps": n, "physics_s": phys[0], "koopman_s": koop[0]})
        lines.append(
            f"| {n * config.control_period_s:g} s | {_fmt(phys[0])} ({_fmt(phys[1])}) | "
            f"{_fmt(koop[0])} ({_fmt(koop[1])}) | {phys[0] / koop[0]:.0f}x |"
        )
    lines += [
        "",
        "Batched Koopman rollouts (100 steps = 1 s each)",
        "| initial states | median (spread) | per state-step |",
        "|---:|---:|---:|",
    ]
    for batch in (1, 100, 10_000):
        koop = stats(time_koopman_steps(model, 100, args.repeats, batch=batch))
        rows.append({"table": "batched", "batch": batch, "koopman_s": koop[0]})
        lines.append(
            f"| {batch} | {_fmt(koop[0])} ({_fmt(koop[1])}) | {_fmt(koop[0] / batch / 100)} |"
        )
    table = "\n".join(lines)
    print(table)
    if args.json:
        write_json(
            Path(args.json),
            {
                "bench": "koopman",
                "model": args.model,
                "rows": rows,
                "n_elements": config.n_elements,
            },
        )
    return 0


def _fmt(seconds: float) -> str:
    if seconds >= 1.0:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.1f} us"


def cmd_reproduce(args: argparse.Namespace) -> int:
    from agents.reproduce import reproduce

    reproduce(Path(args.out), Path(args.data), Path(args.model), bench=not args.skip_bench)
    print(f"report -> {Path(args.out) / 'reproduce.md'}")
    return 0


def register(sub: Any) -> None:
    """Add the model subcommands to the ``softarm`` parser."""
    fit = sub.add_parser("fit", help="fit a Koopman model (EDMD) to a collected dataset")
    fit.add_argument("data", nargs="+", help="one or more dataset folders")
    fit.add_argument("--out", required=True)
    fit.add_argument("--lift", default="paper", choices=list(LIFTS))
    fit.add_argument("--delays", type=int, default=1)
    fit.add_argument("--ridge", type=float, default=0.0)
    fit.set_defaults(func=cmd_fit)

    val = sub.add_parser("validate", help="open-loop validation error (Eq. 11)")
    val.add_argument("model")
    val.add_argument("data")
    val.add_argument("--json")
    val.add_argument("--figure")
    val.set_defaults(func=cmd_validate)

    ev = sub.add_parser("evaluate", help="evaluate an agent on a task")
    ev.add_argument("--agent", default="koopman-mpc", choices=["koopman-mpc", "zero"])
    ev.add_argument("--model")
    ev.add_argument("--target", default="tip")
    ev.add_argument("--tip-target", help="x,y,z [m]")
    ev.add_argument("--episodes", type=int, default=1)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--n-elements", type=int)
    ev.add_argument("--max-steps", type=int, help="episode length (default 300)")
    ev.add_argument("--json")
    ev.set_defaults(func=cmd_evaluate)

    rep = sub.add_parser("reproduce", help="the paper end to end: data, fit, validate, control")
    rep.add_argument("--out", default="results")
    rep.add_argument("--data", default="data/step_a40")
    rep.add_argument("--model", default="models/koopman.npz")
    rep.add_argument("--skip-bench", action="store_true")
    rep.set_defaults(func=cmd_reproduce)
