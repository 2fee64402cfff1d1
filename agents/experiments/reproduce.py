"""The paper's pipeline end to end (``softarm reproduce``), with its figures and tables.

collect (or reuse) the default-protocol data -> fit the paper's lift by EDMD ->
validate (Eq. 11, Fig. 2) -> Koopman-MPC on the paper's tip target, C, S, U, reachable
shapes and reachable tip targets (Figs. 3-5) -> the same with the strain lift and with
the adaptive variant of each -> the paper's tip target held for 10 s by every Koopman
agent (``fig_tip_hold.png``) -> Table II timing -> ``reproduce.md``.

The simulator side (``soft_shape_envs``) is imported inside the functions: importing
``agents`` never loads PyElastica.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation import SETTLE_THRESHOLD_M, EpisodeRecord, evaluate
from agents.experiments.bench import bench_koopman, format_koopman_table
from agents.identification import fit_model
from agents.koopman.lifts import lift_of
from agents.koopman.validation import plot_validation, validate
from agents.mpc.agent import KoopmanMPCAgent, load_agent
from soft_shape_envs import ENV_ID
from soft_shape_envs.collect import CollectionProtocol
from soft_shape_envs.config import RodConfig
from soft_shape_envs.provenance import atomic_write_text, git_commit, write_json
from soft_shape_envs.tables import Align, markdown_table
from soft_shape_envs.tasks import LETTERS, get_task

Log = Callable[[str], None]

PAPER = {
    "min_mean_rmse_m": 6.78e-4,
    "max_mean_rmse_m": 35e-4,
    "speedup": 12.0,
    "tip_time_s": 0.5,
    "shape_error_m": 0.05,
}


def _quiet(message: str) -> None:
    """The default log: nothing."""


STRAIN_DATA = (("piecewise_a600", 600.0, 3), ("piecewise_a1000", 1000.0, 4))
"""Identification data of the strain lift: piecewise-constant actions (10 x 10 s
each) at the amplitudes the letters (600 N*m/m) and the paper's tip target need."""


def _strain_datasets() -> tuple[tuple[str, CollectionProtocol, int], ...]:
    return tuple(
        (
            name,
            CollectionProtocol(
                kind="piecewise",
                amplitude_n_m_per_m=amplitude,
                duration_s=10.0,
                n_train=10,
                n_val=2,
            ),
            seed,
        )
        for name, amplitude, seed in STRAIN_DATA
    )


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``reproduce`` runs; the defaults are the paper's (and the published numbers).

    Attributes:
        rod: the arm, for the data and the control episodes.
        protocol: the paper-lift dataset (seed 0).
        strain_datasets: ``(folder name, protocol, seed)`` of the strain lift's data.
        n_reachable: reachable shapes, large reachable shapes and tip targets, each.
        episode_steps: control episode length (None: the env's 300 steps, 3 s).
        bench_repeats: repeats of the Table II timing.
        hold_steps: length of the paper's tip target held by every Koopman agent, fixed
            and adaptive (1000: 10 s).
        mpc_solver: the MPC's QP solver (``--mpc-solver``; the published numbers: OSQP).
    """

    rod: RodConfig = field(default_factory=RodConfig)
    protocol: CollectionProtocol = field(default_factory=CollectionProtocol)
    strain_datasets: tuple[tuple[str, CollectionProtocol, int], ...] = field(
        default_factory=_strain_datasets
    )
    n_reachable: int = 3
    episode_steps: int | None = None
    bench_repeats: int = 7
    hold_steps: int = 1000
    mpc_solver: str = "osqp"

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` kwargs every control episode shares."""
        kwargs: dict[str, Any] = {"rod_config": self.rod}
        if self.episode_steps is not None:
            kwargs["max_episode_steps"] = self.episode_steps
        return kwargs


def reachable_targets(
    n_shapes: int, n_tips: int, seed: int, config: RodConfig | None = None
) -> dict[str, Any]:
    """Steady states of random constant actions (reachable by construction): shapes
    whose tip moved 5-15 cm, large shapes whose tip moved 35-45 cm, and tip set points
    5-30 cm from rest."""
    from soft_shape_envs.statics import steady_tracking_points

    config = RodConfig() if config is None else config
    rng = np.random.default_rng(seed)
    found: dict[str, list[np.ndarray]] = {"shapes": [], "large_shapes": [], "tips": []}
    wanted = {"shapes": n_shapes, "large_shapes": n_shapes, "tips": n_tips}
    while any(len(found[k]) < wanted[k] for k in found):
        scale = 0.1 if len(found["shapes"]) < n_shapes or len(found["tips"]) < n_tips else 0.4
        points = steady_tracking_points(config, rng.uniform(-scale, scale, 10), 1000.0)
        moved = float(np.linalg.norm(points[-1] - [0.0, 0.0, 1.0]))
        if 0.05 <= moved <= 0.15 and len(found["shapes"]) < n_shapes:
            found["shapes"].append(points[1:])
        elif 0.05 <= moved <= 0.30 and len(found["tips"]) < n_tips:
            found["tips"].append(points[-1])
        elif 0.35 <= moved <= 0.45 and len(found["large_shapes"]) < n_shapes:
            found["large_shapes"].append(points[1:])
    return found


def _run(agent: KoopmanMPCAgent, **env_kwargs: Any) -> tuple[EpisodeRecord, dict[str, Any]]:
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401

    env = gym.make(ENV_ID, **env_kwargs)
    agent.reset_stats()
    [record] = evaluate(agent, env, seeds=[0])
    env.close()
    return record, dict(agent.stats)


def run_tasks(
    model_path: Path,
    config: ReproduceConfig | None = None,
    log: Log = _quiet,
    adaptive: bool = False,
) -> list[dict[str, Any]]:
    """Koopman-MPC (``adaptive``: its adaptive variant) on every task of the paper plus
    reachable shapes and tip targets."""
    config = ReproduceConfig() if config is None else config
    n_reachable = config.n_reachable
    agent = load_agent(
        model_path, adaptive=adaptive, max_torque_density=1000.0, solver=config.mpc_solver
    )
    rows: list[dict[str, Any]] = []
    cases: list[tuple[str, str, dict[str, Any]]] = [
        ("tip [0.1, 0.2, 0.3]", get_task("tip").kind, {"target": "tip"}),
        *((letter, get_task(letter).kind, {"target": letter}) for letter in LETTERS),
    ]
    reachable = reachable_targets(n_reachable, n_reachable, seed=1, config=config.rod)
    for k, points in enumerate(reachable["shapes"]):
        cases.append((f"reachable shape {k + 1}", "shape", {"target": points}))
    for k, points in enumerate(reachable["large_shapes"]):
        cases.append((f"large reachable shape {k + 1}", "shape", {"target": points}))
    for k, tip in enumerate(reachable["tips"]):
        cases.append((f"reachable tip {k + 1}", "tip", {"target": "tip", "tip_target": tuple(tip)}))
    for name, kind, kwargs in cases:
        start = time.perf_counter()
        record, stats = _run(agent, **config.env_kwargs(), **kwargs)
        rows.append(
            {
                "task": name,
                "kind": kind,
                "distance_from_rest_m": _distance_from_rest(record),
                **record.to_dict(),
                "solve_ms_median": stats["solve_ms_median"],
                "solve_ms_p95": stats["solve_ms_p95"],
                "solver_failures": stats["failures"],
                "wall_s": time.perf_counter() - start,
            }
        )
        log(
            f"  {name}: final {record.final_error_m * 100:.3f} cm, at 0.5 s "
            f"{record.error_at_0p5s_m * 100:.2f} cm, solve {stats['solve_ms_median']:.2f} ms"
        )
    return rows


def run_tip_hold(
    model_paths: Sequence[Path], config: ReproduceConfig | None = None, log: Log = _quiet
) -> list[dict[str, Any]]:
    """The paper's tip target for ``config.hold_steps`` steps, every model fixed and
    adaptive: final error, time to 1 cm, the largest error after it and the control
    time per step (one ``predict``: lift, model update, QP)."""
    config = ReproduceConfig() if config is None else config
    rows: list[dict[str, Any]] = []
    for model_path in model_paths:
        for adaptive in (False, True):
            agent = load_agent(
                model_path, adaptive=adaptive, max_torque_density=1000.0, solver=config.mpc_solver
            )
            kwargs = {**config.env_kwargs(), "max_episode_steps": config.hold_steps}
            record, stats = _run(agent, target="tip", **kwargs)
            errors = np.asarray(record.errors_m)
            below = np.flatnonzero(errors < SETTLE_THRESHOLD_M)
            name = lift_of(agent.model.metadata).registry_name(adaptive)
            rows.append(
                {
                    "agent": name,
                    "model": Path(model_path).name,
                    "adaptive": adaptive,
                    "final_error_m": record.final_error_m,
                    "time_to_1cm_s": record.time_to_1cm_s,
                    "max_error_after_1cm_m": float(errors[below[0] :].max())
                    if below.size
                    else None,
                    "control_ms_median": record.control_ms_median,
                    "control_ms_p95": record.control_ms_p95,
                    "solver_failures": stats["failures"],
                    "errors_m": record.errors_m,
                }
            )
            t1 = record.time_to_1cm_s
            log(
                f"  {name}: tip held {config.hold_steps} steps: final "
                f"{record.final_error_m * 100:.3f} cm, 1 cm at "
                f"{'never' if t1 is None else f'{t1:.2f} s'}, control "
                f"{record.control_ms_median:.2f} ms median / {record.control_ms_p95:.2f} ms p95"
            )
    return rows


def plot_tip_hold(rows: list[dict[str, Any]], path: Path) -> Path:
    """Tip distance to the paper's set point over the held episode, every agent."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 3.8), dpi=100)
    ax = figure.add_subplot()
    for row in rows:
        times = np.arange(len(row["errors_m"])) * 0.01
        ax.plot(
            times,
            row["errors_m"],
            label=row["agent"],
            linestyle="-" if row["adaptive"] else "--",
            linewidth=1.8 if row["adaptive"] else 1.2,
        )
    ax.axhline(SETTLE_THRESHOLD_M, color="gray", linestyle=":", label="1 cm")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip distance to [0.1, 0.2, 0.3] m [m]")
    ax.set_yscale("log")
    ax.set_title("The paper's tip target: fixed (dashed) and adaptive (solid) Koopman-MPC")
    ax.legend(fontsize=7, loc="lower left")
    figure.tight_layout()
    figure.savefig(path)
    return path


def _distance_from_rest(record: EpisodeRecord) -> float:
    desired = np.asarray(record.desired_m)
    rest = np.array([[0.0, 0.0, 0.2 * (i + 1)] for i in range(5)])
    rest = rest[-len(desired) :]
    return float(np.linalg.norm(desired[-1] - rest[-1]))


def plot_figures(rows: list[dict[str, Any]], out_dir: Path, suffix: str = "") -> list[Path]:
    """Figs. 3 (tip distance over time), 4 (final shapes vs references), 5 (S errors)."""
    from matplotlib.figure import Figure

    paths = []
    figure = Figure(figsize=(6, 3.5), dpi=100)
    ax = figure.add_subplot()
    for row in rows:
        if row["kind"] == "tip":
            times = np.arange(len(row["errors_m"])) * 0.01
            ax.plot(times, row["errors_m"], label=row["task"])
    ax.axvline(0.5, color="gray", linestyle=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tip distance to set point [m]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    figure.tight_layout()
    paths.append(out_dir / f"fig3_tip{suffix}.png")
    figure.savefig(paths[-1])

    letters = [row for row in rows if row["task"] in LETTERS]
    figure = Figure(figsize=(4 * len(letters), 4), dpi=100)
    for k, row in enumerate(letters):
        ax = figure.add_subplot(1, len(letters), k + 1, projection="3d")
        final = np.vstack([[0.0, 0.0, 0.0], row["final_achieved_m"]])
        reference = np.vstack([[0.0, 0.0, 0.0], row["desired_m"]])
        ax.plot(*reference.T, "o--", color="gray", label="reference")
        ax.plot(*final.T, "o-", color="tab:green", linewidth=3, label="Koopman-MPC")
        ax.set_title(f"{row['task']}: final error {row['final_error_m'] * 100:.1f} cm")
        ax.set_xlim(-0.8, 0.8)
        ax.set_ylim(-0.8, 0.8)
        ax.set_zlim(0.0, 1.0)
        ax.view_init(elev=10, azim=-90)  # the letters lie in the x-z plane
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend(fontsize=7)
    figure.tight_layout()
    paths.append(out_dir / f"fig4_shapes{suffix}.png")
    figure.savefig(paths[-1])

    [s_row] = [row for row in rows if row["task"] == "S"]
    figure = Figure(figsize=(6, 3.5), dpi=100)
    ax = figure.add_subplot()
    errors = np.asarray(s_row["final_point_abs_xyz_m"])
    width = 0.25
    for axis, name in enumerate("xyz"):
        ax.bar(np.arange(2, 7) + (axis - 1) * width, errors[:, axis], width, label=name)
    ax.set_xlabel("tracking point")
    ax.set_ylabel("|final error| [m]")
    ax.set_title("S shape: per-point error (Fig. 5)")
    ax.legend()
    figure.tight_layout()
    paths.append(out_dir / f"fig5_s_errors{suffix}.png")
    figure.savefig(paths[-1])
    return paths


def write_report(document: dict[str, Any], path: Path) -> None:
    """``reproduce.md``: the paper's figures beside ours (generated, never hand-edited)."""
    lines = [
        "# Reproduction of Singh, Sun & Zhao (ACC 2023)",
        "",
        f"Generated by `softarm reproduce` at commit `{document['commit']}` "
        f"({document['wall_s'] / 60:.1f} min on this machine). Model: the paper's lift "
        "(d = 1, 47 observables) fitted on the paper's protocol (30 + 6 step trajectories, "
        f"{document['protocol']['amplitude_n_m_per_m']:g} N*m/m, 20 s each); default rod "
        "(50 elements, AnalyticalLinearDamper 10); Koopman-MPC with Nh = 25.",
        "",
        _comparison_table(document),
    ]
    hold = document.get("tip_hold", [])
    if hold:
        steps = len(hold[0]["errors_m"]) - 1
        lines += [
            "",
            f"## The paper's tip target held for {steps / 100:g} s",
            "",
            "Every Koopman agent on `--target tip --max-steps "
            f"{steps}` (`fig_tip_hold.png`); control time is one `predict` call (lift, "
            "model update, re-condensing, QP).",
            "",
            _hold_table(hold),
        ]
    if document.get("bench"):
        lines += ["", "## Speed (Table II)", "", document["bench"]]
    lines += [
        "",
        "Figures: `fig2_validation.png`, `fig3_tip.png`, `fig4_shapes.png`, `fig5_s_errors.png`"
        " (`_strain` for the strain lift), `fig_tip_hold.png`.",
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def _comparison_table(document: dict[str, Any]) -> str:
    """The paper's numbers beside ours: validation, each task with both lifts fixed and
    adaptive, and the worst MPC solve time of each column."""
    val = document["validation"]
    rows: list[list[str]] = [
        ["validation min mean RMSE (Eq. 11)", "6.78e-4 m", f"{val['min_mean_rmse_m']:.2e} m"],
        ["validation max mean RMSE (Eq. 11)", "35e-4 m", f"{val['max_mean_rmse_m']:.2e} m"],
        ["RMSE at the 25-step horizon", "-", f"{val['horizon_rmse_m']:.2e} m"],
    ]
    rows = [[*row, "", "", ""] for row in rows]
    columns = ("strain_tasks", "adaptive_tasks", "strain_adaptive_tasks")
    others = [{row["task"]: row for row in document.get(key, [])} for key in columns]
    for row in document["tasks"]:
        paper = PAPER_RESULTS.get(row["task"], "-")
        rows.append(
            [
                f"{row['task']} (tip of the target {row['distance_from_rest_m'] * 100:.0f} cm "
                "from rest): error at 0.5 s / final / time to 1 cm",
                paper,
                _cell(row),
                *(_cell(other[row["task"]]) if row["task"] in other else "" for other in others),
            ]
        )
    solve_cells = []
    for key in ("tasks", *columns):
        tasks = document.get(key, [])
        solve = [row["solve_ms_median"] for row in tasks] or [float("nan")]
        p95 = [row["solve_ms_p95"] for row in tasks] or [float("nan")]
        solve_cells.append(f"{max(solve):.2f} ms / {max(p95):.2f} ms")
    rows.append(["MPC solve per step (median / p95, worst task)", "-", *solve_cells])
    headers = ("figure", "paper", "ours: paper's lift", "ours: strain lift")
    return markdown_table([*headers, "paper's lift, adaptive", "strain lift, adaptive"], rows)


PAPER_RESULTS = {
    "tip [0.1, 0.2, 0.3]": "reached within 0.5 s",
    "C": "< 5 cm",
    "S": "< 5 cm",
    "U": "< 5 cm",
}
"""The paper's result for each task (its Figs. 3-5), beside ours in ``reproduce.md``."""


def _hold_table(hold: Sequence[dict[str, Any]]) -> str:
    """Every Koopman agent holding the paper's tip target."""
    rows = []
    for row in hold:
        t1, after = row["time_to_1cm_s"], row["max_error_after_1cm_m"]
        rows.append(
            [
                row["agent"],
                row["model"],
                f"{row['final_error_m'] * 100:.3f} cm",
                "never" if t1 is None else f"{t1:.2f} s",
                "-" if after is None else f"{after * 100:.2f} cm",
                f"{row['control_ms_median']:.2f} / {row['control_ms_p95']:.2f} ms",
            ]
        )
    headers = ("agent", "model", "final error", "time to 1 cm", "largest error after it")
    align: list[Align] = ["left", "left", "right", "right", "right", "right"]
    return markdown_table([*headers, "control per step (median / p95)"], rows, align)


def _cell(row: dict[str, Any]) -> str:
    t1 = row["time_to_1cm_s"]
    return (
        f"{row['error_at_0p5s_m'] * 100:.2f} cm / {row['final_error_m'] * 100:.3f} cm / "
        f"{'never' if t1 is None else f'{t1:.2f} s'}"
    )


def reproduce(
    out_dir: Path,
    data_dir: Path,
    model_path: Path,
    bench: bool = True,
    log: Log = _quiet,
    config: ReproduceConfig | None = None,
) -> dict[str, Any]:
    """Run the whole pipeline; returns the JSON document also written to ``out_dir``.

    Args:
        out_dir: ``reproduce.md``, ``reproduce.json`` and the figures.
        data_dir: the paper-protocol dataset (collected if missing, resumed if partial);
            the strain lift's datasets go beside it (:data:`STRAIN_DATA`).
        model_path: the paper-lift model file (written); the strain model is written
            beside it as ``<stem>_strain.npz``.
        bench: time Table II (``bench_koopman.json``).
        log: called with each progress line (``print`` in ``softarm reproduce``).
        config: what to run (default: the paper's protocol and the published setup).
    """
    from soft_shape_envs.collect import collect
    from soft_shape_envs.dataset import load_split

    config = ReproduceConfig() if config is None else config

    progress = log is not _quiet  # the collection's progress bar (tqdm, with its ETA)
    start = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    protocol = config.protocol
    log(f"1/6 data: {data_dir} (collected if missing, resumed if partial)")
    collect(data_dir, config.rod, protocol, seed=0, progress=progress)
    log(f"2/6 fit the paper's lift: {model_path}")
    model = fit_model([data_dir], "paper")
    model.save(model_path)
    log("3/6 validate")
    report = validate(model, load_split(data_dir, "val"))
    plot_validation(report, out_dir / "fig2_validation.png")
    log("4/6 control with the paper's lift")
    rows = run_tasks(model_path, config, log)
    plot_figures(rows, out_dir)
    log("5/6 beyond the paper: the strain lift")
    strain_dirs = []
    for name, strain_protocol, seed in config.strain_datasets:
        strain_dir = data_dir.parent / name
        collect(strain_dir, config.rod, strain_protocol, seed=seed, progress=progress)
        strain_dirs.append(strain_dir)
    strain_model_path = model_path.with_name(model_path.stem + "_strain.npz")
    fit_model(strain_dirs, "strain").save(strain_model_path)
    strain_rows = run_tasks(strain_model_path, config, log)
    plot_figures(strain_rows, out_dir, suffix="_strain")
    log("   adaptive Koopman-MPC (the model keeps learning online), both lifts")
    adaptive_rows = run_tasks(model_path, config, log, adaptive=True)
    strain_adaptive_rows = run_tasks(strain_model_path, config, log, adaptive=True)
    log(f"   the paper's tip target held for {config.hold_steps} steps")
    hold_rows = run_tip_hold([model_path, strain_model_path], config, log)
    plot_tip_hold(hold_rows, out_dir / "fig_tip_hold.png")
    table = ""
    if bench:
        log("6/6 Table II timing")
        timing = bench_koopman(model_path, repeats=config.bench_repeats)
        write_json(out_dir / "bench_koopman.json", timing)
        table = format_koopman_table(timing) + "\n"
        log(table)
    document = {
        "commit": git_commit(),
        "protocol": asdict(protocol),
        "validation": {k: v for k, v in report.items() if k != "trajectories"},
        "validation_per_trajectory_mean_rmse_m": [t["mean_rmse_m"] for t in report["trajectories"]],
        "tasks": rows,
        "strain_tasks": strain_rows,
        "adaptive_tasks": adaptive_rows,
        "strain_adaptive_tasks": strain_adaptive_rows,
        "tip_hold": hold_rows,
        "bench": table,
        "wall_s": time.perf_counter() - start,
    }
    write_json(out_dir / "reproduce.json", document, indent=1)
    write_report(document, out_dir / "reproduce.md")
    return document
