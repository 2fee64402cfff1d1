"""The physical-limit table: fastest reach and hold found per task, beside the MPC's.

Reads the ``softarm limit`` results ``LIMITS/<task>_<objective>/limit.json`` (objective
``reach`` or ``hold``), runs the MPC agent once per task on the default arm for the same
times, and writes ``OUT/limit.md``, ``OUT/limit.json`` and each search's result and figure
(``OUT/<task>_<objective>.json`` and ``.png``). The searches are made by, for example::

    softarm limit --target tip --objective reach --out LIMITS/tip_reach --horizon 2.5 \\
        --knots 0,0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.6,0.8,1.0,1.25,1.5,2.0 \\
        --generations 25 --restarts 2 --sigma 0.05 \\
        --start-agent koopman-mpc-strain-adaptive --start-model models/koopman_strain.npz

Then::

    python examples/limit_table.py LIMITS --model models/koopman_strain.npz --out results/limit
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import soft_shape_envs
from agents.evaluation import run_episode
from agents.experiments.limit import OBJECTIVES, arrival_times, budget_table
from agents.registry import make_agent
from soft_shape_envs.executors import make_executor, run_jobs
from soft_shape_envs.provenance import atomic_write_text, git_commit
from soft_shape_envs.tables import markdown_table

TASKS = ("tip", "C", "S", "U")
PERIOD_S = 0.01
HOLD_S = 2.0
"""The hold window [s] (``softarm limit``'s default)."""
SECONDS = {"tip": 10.0, "C": 5.0, "S": 5.0, "U": 5.0}
"""Episode length of the MPC runs per task [s]."""


def mpc_times(agent: str, model: str, task: str, out: Path) -> dict[str, Any]:
    """The agent's first time within 1 cm and its first time from which it stays within
    1 cm for :data:`HOLD_S` [s], on one :data:`SECONDS` episode (None: never); cached in
    ``out/mpc_<task>_<agent>.json`` (a rerun reads it)."""
    path = out / f"mpc_{task}_{agent}.json"
    if path.exists():
        cached: dict[str, Any] = json.loads(path.read_text())
        return cached
    steps = round(SECONDS[task] / PERIOD_S)
    env = gym.make(soft_shape_envs.ENV_ID, target=task, max_episode_steps=steps)
    predictor = make_agent(agent, model, float(env.unwrapped.max_torque_density))  # type: ignore[attr-defined]
    record = run_episode(predictor, env, seed=0)
    env.close()
    errors = np.asarray(record.errors_m[1:])
    times = arrival_times(errors, PERIOD_S, 0.01, round(HOLD_S / PERIOD_S))
    result = {"agent": agent, "model": model, "seconds": SECONDS[task]}
    result |= {"reach_s": times.reach_s, "hold_s": times.hold_s}
    atomic_write_text(path, json.dumps(result))
    return result


def shown(seconds: float | None) -> str:
    return "none found" if seconds is None else f"{seconds:.2f} s"


def budget_text(document: dict[str, Any]) -> str:
    """``N rollouts, W s`` and the best after a quarter and half of the budget."""
    curve = [(int(n), best) for n, best in document["budget_curve"]]
    steps = "; ".join(f"{n}: {shown(best)}" for n, best in budget_table(curve, points=3))
    return f"{document['evaluations']} rollouts, {document['wall_clock_s']:.0f} s ({steps})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("limits", help="folder of <task>_<objective>/limit.json")
    parser.add_argument("--model", required=True, help="strain-lift model of the MPC agents")
    parser.add_argument("--out", required=True)
    parser.add_argument("--agent", default="koopman-mpc-strain-adaptive")
    parser.add_argument("--tip-agent", default="koopman-mpc-strain-fast")
    parser.add_argument("--jobs", type=int, default=1, help="MPC episodes run in parallel")
    args = parser.parse_args()
    root, out = Path(args.limits), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [(args.agent, args.model, task, out) for task in TASKS]
    runs.insert(1, (args.tip_agent, args.model, "tip", out))
    with make_executor("process", max_workers=args.jobs) as executor:
        measured = run_jobs(mpc_times, runs, executor)
    by_task: dict[str, list[dict[str, Any]]] = {task: [] for task in TASKS}
    for run, result in zip(runs, measured, strict=True):
        by_task[run[2]].append(result)
    rows, document = [], {"commit": git_commit(), "tasks": {}}
    for task in TASKS:
        found = {o: root / f"{task}_{o}" / "limit.json" for o in OBJECTIVES}
        limits = {o: json.loads(p.read_text()) for o, p in found.items() if p.exists()}
        for objective in limits:
            for suffix in (".png", ".json"):
                source = found[objective].with_suffix(suffix)
                shutil.copyfile(source, out / f"{task}_{objective}{suffix}")
        mpc = by_task[task]
        document["tasks"][task] = {"limits": limits, "mpc": mpc}
        for objective in OBJECTIVES:
            limit = limits.get(objective)
            searched = None if limit is None else limit["best_time_s"]
            times = [t for t in [searched] + [m[f"{objective}_s"] for m in mpc] if t is not None]
            closed_loop = "; ".join(f"{m['agent']} {shown(m[f'{objective}_s'])}" for m in mpc)
            rows.append(
                [
                    task,
                    objective,
                    "not searched" if limit is None else shown(searched),
                    "-" if limit is None else budget_text(limit),
                    closed_loop,
                    shown(min(times)) if times else "none found",
                ]
            )
    atomic_write_text(out / "limit.json", json.dumps(document, indent=1))
    headers = (
        "task",
        "objective",
        "search: fastest found",
        "search budget (best after N rollouts)",
        "MPC closed loop",
        "bound",
    )
    text = "\n".join(
        [
            "# The physical limit: fastest admissible reach and hold found (1 cm)\n",
            f"Made by `python examples/limit_table.py {args.limits} --model {args.model} "
            f"--out {args.out}` at {git_commit()}. *reach*: first time the tracking error is "
            f"below 1 cm; *hold*: first time from which it stays below 1 cm for {HOLD_S:g} s. "
            "Each time is an upper bound on the true minimum (an admissible actuation that "
            "does it, re-simulated); the budget column shows how the search's score (the "
            "arrival refined between control steps, plus the penalty of candidates outside "
            "the box) fell with the rollouts spent. MPC: the agents' times on the default "
            "arm, model "
            f"`{args.model}`, 10 s (tip) or 5 s (letters). The MPC's applied actions are "
            "an admissible open-loop actuation too (the env is deterministic: replayed, "
            "they do the same), so the bound is the smaller of the search's and the MPC's times.\n",
            markdown_table(headers, rows, ["left", "left", "right", "left", "left", "right"]),
        ]
    )
    atomic_write_text(out / "limit.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main()
