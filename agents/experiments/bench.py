"""Table II of the paper: physics substeps against Koopman steps, as rows and a table.

:func:`bench_koopman` times and returns rows; :func:`format_koopman_table` turns them
into the Markdown ``softarm bench koopman`` prints and ``reproduce.md`` embeds.
"""

from __future__ import annotations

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
