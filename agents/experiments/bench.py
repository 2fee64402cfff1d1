"""Table II of the paper (physics substeps against Koopman steps) and the MPC's QP
solvers compared, as rows and tables.

:func:`bench_koopman` times and returns rows; :func:`format_koopman_table` turns them
into the Markdown ``softarm bench koopman`` prints and ``reproduce.md`` embeds.
:func:`bench_mpc` / :func:`format_mpc_table` do the same for ``softarm bench mpc``, and
:func:`bench_control` / :func:`format_control_table` for ``softarm bench control`` (any
registered agents' control time per step, interleaved in one run).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.koopman.bench import time_koopman_steps
from agents.koopman.edmd import KoopmanModel
from soft_shape_envs.tables import markdown_table

TABLE_II_STEPS = (1, 10, 100, 1_000, 10_000, 100_000)
EQUAL_TIME_STEPS = (1, 10, 100, 1_000)
BATCH_SIZES = (1, 100, 10_000)


def _median_and_spread(times_s: list[float]) -> tuple[float, float]:
    values = np.array(times_s)
    return float(np.median(values)), float(values.max() - values.min())


def bench_koopman(model_path: Path | str, repeats: int = 7) -> dict[str, Any]:
    """Time the model file's rollouts against PyElastica on the rod it was fitted on.

    Rows (median and spread = max - min over repeats, [s]): ``"II"`` (N physics
    substeps vs N Koopman steps), ``"equal_time"`` (N Koopman steps vs the 100 N
    substeps that simulate the same time), ``"batched"`` (100-step rollouts of many
    initial states at once). The largest sizes run 3 repeats.

    Returns:
        ``{"bench": "koopman", "model", "rows", "n_elements", "control_period_s"}``.
    """
    from soft_shape_envs.bench import time_physics_substeps
    from soft_shape_envs.config import RodConfig

    model = KoopmanModel.load(Path(model_path))
    config = RodConfig.from_dict(model.metadata["dataset"]["rod_config"])
    rows: list[dict[str, Any]] = []
    for n in TABLE_II_STEPS:
        phys = _median_and_spread(time_physics_substeps(config, n, repeats if n <= 10_000 else 3))
        koop = _median_and_spread(time_koopman_steps(model, n, repeats))
        rows.append(_row("II", n, phys, koop))
    substeps = config.substeps_per_control
    for n in EQUAL_TIME_STEPS:
        phys = _median_and_spread(
            time_physics_substeps(config, n * substeps, repeats if n <= 100 else 3)
        )
        koop = _median_and_spread(time_koopman_steps(model, n, repeats))
        rows.append(_row("equal_time", n, phys, koop))
    for batch in BATCH_SIZES:
        koop = _median_and_spread(time_koopman_steps(model, 100, repeats, batch=batch))
        rows.append(
            {"table": "batched", "batch": batch, "koopman_s": koop[0], "koopman_spread_s": koop[1]}
        )
    return {
        "bench": "koopman",
        "model": str(model_path),
        "rows": rows,
        "n_elements": config.n_elements,
        "control_period_s": config.control_period_s,
    }


def _row(
    table: str, steps: int, physics: tuple[float, float], koopman: tuple[float, float]
) -> dict[str, Any]:
    return {
        "table": table,
        "steps": steps,
        "physics_s": physics[0],
        "koopman_s": koopman[0],
        "physics_spread_s": physics[1],
        "koopman_spread_s": koopman[1],
    }


def format_duration(seconds: float) -> str:
    """``1.23 s``, ``4.56 ms`` or ``7.8 us``."""
    if seconds >= 1.0:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.1f} us"


def format_koopman_table(document: dict[str, Any]) -> str:
    """The three Markdown tables of :func:`bench_koopman`'s document."""
    fmt = format_duration
    rows = document["rows"]
    period_s = document["control_period_s"]

    def timed(row: dict[str, Any], first: str) -> list[str]:
        return [
            first,
            f"{fmt(row['physics_s'])} ({fmt(row['physics_spread_s'])})",
            f"{fmt(row['koopman_s'])} ({fmt(row['koopman_spread_s'])})",
            f"{row['physics_s'] / row['koopman_s']:.0f}x",
        ]

    timing = ("physics median (spread)", "Koopman median (spread)", "ratio")
    table_ii = [timed(r, str(r["steps"])) for r in rows if r["table"] == "II"]
    equal = [timed(r, f"{r['steps'] * period_s:g} s") for r in rows if r["table"] == "equal_time"]
    batched = [
        [
            r["batch"],
            f"{fmt(r['koopman_s'])} ({fmt(r['koopman_spread_s'])})",
            fmt(r["koopman_s"] / r["batch"] / 100),
        ]
        for r in rows
        if r["table"] == "batched"
    ]
    return "\n".join(
        [
            "Table II (paper: N physics substeps of dt = 1e-4 s vs N Koopman steps of Ts = 0.01 s)",
            markdown_table(("steps", *timing), table_ii, ["right"] * 4),
            "",
            "Equal simulated time (N Koopman steps = 100 N physics substeps)",
            markdown_table(("simulated time", *timing), equal, ["right"] * 4),
            "",
            "Batched Koopman rollouts (100 steps = 1 s each)",
            markdown_table(
                ("initial states", "median (spread)", "per state-step"), batched, ["right"] * 3
            ),
        ]
    )


MPC_BENCH_TASKS = ("C", "S", "U", "tip")
"""The tasks ``softarm bench mpc`` runs: the letters and the paper's tip target."""


def bench_mpc(
    model_path: Path | str,
    solvers: Sequence[str] = ("osqp", "proxsuite"),
    tasks: Sequence[str] = MPC_BENCH_TASKS,
    steps: int = 100,
    n_elements: int | None = None,
    adaptive: bool = False,
) -> dict[str, Any]:
    """Time the MPC's QP per control step with each solver, in closed loop on the arm.

    Every solver runs the same episodes (reset seed 0, ``steps`` control steps per task)
    with the model file's agent (:func:`agents.mpc.agent.load_agent`); a step's time is
    the linear term plus the solve (``KoopmanMPCAgent.solve_times_s``).

    Returns:
        ``{"bench": "mpc", "model", "steps", "adaptive", "rows"}``: one row per task and
        solver with ``solve_ms_median``, ``solve_ms_p95``, ``failures``,
        ``final_error_m`` and ``ratio_to_first`` (the first solver's median over this
        one's: above 1 is faster than it).
    """
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from agents.mpc.agent import load_agent
    from agents.mpc.qp import check_solver_name

    for name in solvers:
        check_solver_name(name)
    env_kwargs: dict[str, Any] = {"max_episode_steps": steps}
    if n_elements is not None:
        env_kwargs["n_elements"] = n_elements
    rows: list[dict[str, Any]] = []
    for task in tasks:
        baseline = None
        for solver in solvers:
            env = gym.make("SoftArmShape-v0", target=task, **env_kwargs)
            try:
                scale = float(env.unwrapped.max_torque_density)  # type: ignore[attr-defined]
                agent = load_agent(model_path, adaptive, max_torque_density=scale, solver=solver)
                final_error_m = _closed_loop_error(agent, env, steps)
            finally:
                env.close()
            stats = agent.stats
            baseline = stats["solve_ms_median"] if baseline is None else baseline
            rows.append(
                {
                    "task": task,
                    "solver": solver,
                    "solve_ms_median": stats["solve_ms_median"],
                    "solve_ms_p95": stats["solve_ms_p95"],
                    "failures": stats["failures"],
                    "final_error_m": final_error_m,
                    "ratio_to_first": baseline / stats["solve_ms_median"],
                }
            )
    return {
        "bench": "mpc",
        "model": str(model_path),
        "steps": steps,
        "adaptive": adaptive,
        "rows": rows,
    }


def _closed_loop_error(agent: Any, env: Any, steps: int) -> float:
    """Run one episode of ``steps`` steps from reset seed 0; the final tracking error [m]."""
    from agents.evaluation import tell_task

    tell_task(agent, env)
    obs, info = env.reset(seed=0)
    for k in range(steps):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return float(info["tracking_error_m"])


def format_mpc_table(document: dict[str, Any]) -> str:
    """The Markdown table of :func:`bench_mpc`'s document."""
    first = document["rows"][0]["solver"] if document["rows"] else ""
    title = (
        f"MPC QP per control step, {document['steps']} closed-loop steps per task "
        f"({'adaptive' if document['adaptive'] else 'fixed'} agent of {document['model']})"
    )
    headers = ("task", "solver", "median", "p95", f"speed-up vs {first}", "failures", "final error")
    rows = [
        [
            row["task"],
            row["solver"],
            f"{row['solve_ms_median']:.3f} ms",
            f"{row['solve_ms_p95']:.3f} ms",
            f"{row['ratio_to_first']:.2f}x",
            row["failures"],
            f"{row['final_error_m'] * 100:.2f} cm",
        ]
        for row in document["rows"]
    ]
    align = ["left", "left"] + ["right"] * 5
    return "\n".join([title, markdown_table(headers, rows, align)])


def bench_control(
    agents: Sequence[tuple[str, Path | str | None]],
    task: str = "heldout",
    episodes: int = 5,
    n_elements: int | None = None,
) -> dict[str, Any]:
    """Time each agent's ``predict`` per control step in closed loop, interleaved.

    Episode ``k`` (reset seed ``k``; on ``"heldout"``, held-out target ``k``) runs every
    agent in turn before episode ``k + 1``, so a load on the shared machine falls on all
    of them alike; a step's time is the board's ``control_ms`` (one ``predict`` call,
    :func:`agents.evaluation.evaluate`).

    Args:
        agents: ``(name, source)`` of registered agents; the first is the baseline.
        task: a registered task or ``"heldout"``.
        episodes: episodes per agent.
        n_elements: rod elements (None: the env's 50).

    Returns:
        ``{"bench": "control", "task", "episodes", "rows"}``: per agent its episodes'
        median control time (``control_ms_median``, the median of the episodes' medians,
        and ``control_ms_spread``, their max - min), ``control_ms_p95`` (median of the
        episodes' 95th percentiles), ``final_error_m`` (mean) and ``ratio_to_first``
        (this agent's median over the first's: below 1 is faster).
    """
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)
    from agents.evaluation import evaluate
    from agents.experiments.result_files import board_env_kwargs
    from agents.registry import make_agent
    from soft_shape_envs import ENV_ID

    if not agents or episodes < 1:
        raise ValueError(f"bench control needs agents and episodes >= 1, got {agents}, {episodes}")
    env_kwargs: dict[str, Any] = {} if n_elements is None else {"n_elements": n_elements}
    env = gym.make(ENV_ID, **board_env_kwargs(task, env_kwargs))
    try:
        scale = float(env.unwrapped.max_torque_density)  # type: ignore[attr-defined]
        built = [make_agent(name, source, scale) for name, source in agents]
        records: list[list[Any]] = [[] for _ in agents]
        for seed in range(episodes):
            for agent, runs in zip(built, records, strict=True):
                runs += evaluate(agent, env, [seed])
    finally:
        env.close()
    rows: list[dict[str, Any]] = []
    for (name, source), runs in zip(agents, records, strict=True):
        medians = [r.control_ms_median for r in runs]
        rows.append(
            {
                "agent": name,
                "source": None if source is None else str(source),
                "control_ms_median": float(np.median(medians)),
                "control_ms_spread": float(np.max(medians) - np.min(medians)),
                "control_ms_p95": float(np.median([r.control_ms_p95 for r in runs])),
                "final_error_m": float(np.mean([r.final_error_m for r in runs])),
            }
        )
    for row in rows:
        row["ratio_to_first"] = row["control_ms_median"] / rows[0]["control_ms_median"]
    return {"bench": "control", "task": task, "episodes": episodes, "rows": rows}


def format_control_table(document: dict[str, Any]) -> str:
    """The Markdown table of :func:`bench_control`'s document."""
    first = document["rows"][0]["agent"] if document["rows"] else ""
    title = (
        f"Control time per step on {document['task']}, {document['episodes']} episodes per "
        "agent, interleaved (median of the episodes' medians, their spread max - min)"
    )
    headers = ("agent", "source", "median", "spread", "p95", f"time vs {first}", "final error")
    rows = [
        [
            row["agent"],
            Path(row["source"]).name if row["source"] else "",
            f"{row['control_ms_median']:.3f} ms",
            f"{row['control_ms_spread']:.3f} ms",
            f"{row['control_ms_p95']:.3f} ms",
            f"{row['ratio_to_first']:.3f}x",
            f"{row['final_error_m'] * 100:.3f} cm",
        ]
        for row in document["rows"]
    ]
    align = ["left", "left"] + ["right"] * 5
    return "\n".join([title, markdown_table(headers, rows, align)])
