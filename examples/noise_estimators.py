"""The strain agents' state estimators under sensor noise, on the robustness grid.

Three estimators of the same agents (``koopman-mpc-strain`` and its adaptive variant):

- ``kalman``: the default, a Kalman filter on the lifted model told the cell's sensor
  noise (``MPCSettings.observation_noise_std``, as the grid tells every MPC agent);
- ``expfilter``: the previous exponential observation filter at its best gain, 0.5
  (``state_estimator="measured"``, ``observation_filter_gain=0.5``);
- ``nofilter``: the measurement as the state (``state_estimator="measured"``).

The cells are the robustness grid's (:func:`agents.experiments.robustness.run_robustness`,
resumable: an interrupted run keeps its finished cells): letters and the tip with 5 mm
noise; the tip, the letters and the held-out targets with 1 mm noise; and, for the
default agents, the nominal arm. Prints a Markdown table of final errors [cm] (held-out:
mean and worst). The variants are registered agents of this module, so the grid's
worker processes (forked) know them.

    python examples/noise_estimators.py --model /work/store/models/strain_s0.npz \\
        --out /work/store/estim/grid_s0 [--heldout 20] [--estimators kalman,expfilter]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.experiments.robustness import PERTURBATIONS, AgentEntry, run_robustness
from agents.registry import AGENTS, AgentContext, AgentSpec, register_agent
from soft_shape_envs.executors import make_executor
from soft_shape_envs.provenance import write_json

BASES = ("koopman-mpc-strain", "koopman-mpc-strain-adaptive")
VARIANTS: Mapping[str, Mapping[str, Any]] = {
    "expfilter": {"state_estimator": "measured", "observation_filter_gain": 0.5},
    "nofilter": {"state_estimator": "measured"},
}
"""The estimators compared with the default Kalman filter: MPCSettings overrides."""


def _variant_factory(base: str, overrides: Mapping[str, Any]) -> Callable[[AgentContext], Any]:
    def build(context: AgentContext) -> Any:
        from agents.mpc.agent import load_agent

        assert context.source is not None
        return load_agent(
            context.source,
            adaptive=base.endswith("adaptive"),
            max_torque_density=context.max_torque_density,
            **overrides,
        )

    return build


def register_variants() -> None:
    """Register ``<base>-<variant>`` for every base agent and variant (once)."""
    for base in BASES:
        for variant, overrides in VARIANTS.items():
            name = f"{base}-{variant}"
            if name not in AGENTS:
                spec = AGENTS[base]
                description = f"{base} with {dict(overrides)}"
                factory = _variant_factory(base, overrides)
                register_agent(AgentSpec(name, description, factory, "model file", spec.colour))


def agent_name(base: str, estimator: str) -> str:
    """The registry name of ``base`` with ``estimator`` (``kalman`` is the default)."""
    return base if estimator == "kalman" else f"{base}-{estimator}"


def run_cells(
    model: str,
    out: Path,
    estimators: Sequence[str],
    n_heldout: int,
    workers: int,
    nominal: bool = True,
) -> list[dict[str, Any]]:
    """Every cell of the comparison (resumed from ``out``; ``nominal``: also the
    default agents on the nominal arm); returns the cell rows."""
    register_variants()
    rows: list[dict[str, Any]] = []
    for estimator in estimators:
        agents = [AgentEntry(agent_name(base, estimator), model) for base in BASES]
        calls = [  # (perturbations, held-out targets): what each estimator is measured on
            (["noise 5 mm"], 0),
            (
                ["noise 1 mm"] + (["nominal"] if estimator == "kalman" and nominal else []),
                n_heldout,
            ),
        ]
        for names, heldout in calls:
            executor = make_executor("process", max_workers=workers)
            try:
                document = run_robustness(
                    out / estimator / names[0].replace(" ", "_"),
                    agents,
                    perturbations={n: PERTURBATIONS[n] for n in names},
                    n_heldout=heldout,
                    executor=executor,
                    progress=True,
                    plots=False,
                )
            finally:
                executor.shutdown(cancel_futures=True)
            rows += [{**row, "estimator": estimator} for row in document["rows"]]
    return rows


def read_cells(out: Path) -> list[dict[str, Any]]:
    """Every cell file under ``out`` (``<estimator>/<grid>/cells/...``), as rows."""
    rows = []
    for path in sorted(out.glob("*/*/cells/**/*.json")):
        estimator = path.relative_to(out).parts[0]
        rows.append({**json.loads(path.read_text()), "estimator": estimator})
    return rows


def summary(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per base agent, estimator and perturbation: letters, tip and held-out [cm]."""
    groups: dict[tuple[str, str, str], dict[str, float]] = {}
    for row in rows:
        base = next(b for b in reversed(BASES) if row["agent"].startswith(b))
        key = (base, row["estimator"], row["perturbation"])
        groups.setdefault(key, {})[row["task"]] = 100 * float(row["final_error_m"])
    table = []
    for (base, estimator, perturbation), cells in sorted(groups.items()):
        heldout = [v for k, v in cells.items() if k.startswith("heldout")]
        entry: dict[str, Any] = {"agent": base, "estimator": estimator, "noise": perturbation}
        for task in ("tip", "C", "S", "U"):
            entry[task] = cells.get(task)
        entry["held-out mean"] = float(np.mean(heldout)) if heldout else None
        entry["held-out worst"] = float(np.max(heldout)) if heldout else None
        entry["n held-out"] = len(heldout)
        table.append(entry)
    return table


def main() -> None:
    from soft_shape_envs.tables import markdown_table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="a strain-lift model file")
    parser.add_argument("--out", required=True, type=Path, help="the grids' folder")
    parser.add_argument("--estimators", default="kalman,expfilter,nofilter")
    parser.add_argument("--heldout", type=int, default=20, help="held-out targets")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--summary-only", action="store_true", help="tabulate the cell files in --out, run nothing"
    )
    parser.add_argument(
        "--no-nominal",
        action="store_true",
        help="skip the nominal arm (told no noise, every estimator is the measured state)",
    )
    args = parser.parse_args()
    estimators = args.estimators.split(",")
    if args.summary_only:
        rows = [r for r in read_cells(args.out) if r["estimator"] in estimators]
    else:
        rows = run_cells(
            args.model, args.out, estimators, args.heldout, args.workers, not args.no_nominal
        )
    table = summary(rows)
    write_json(args.out / "summary.json", {"model": args.model, "rows": table})
    columns = list(table[0])
    print(f"final error [cm] after 3 s, {args.model}\n")
    print(markdown_table(columns, [[_cell(r[c]) for c in columns] for r in table]))


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if isinstance(value, float) else str(value)


if __name__ == "__main__":
    main()
