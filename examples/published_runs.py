"""Rebuild the RL runs behind the leaderboard's rows, then publish them (resumable).

Each run is ``softarm train`` with the leaderboard's budget and hyperparameter file
(the commands of docs/rl.md); a run folder that exists is resumed from its newest
checkpoint, one that is complete is skipped. ``--export`` then writes every complete
run to ``policies/`` with ``softarm export-policy`` (no optimizer state, replay buffer
or checkpoints). Training uses one process at a time; run two copies with disjoint
``--only`` lists to use two cores.

    python examples/published_runs.py --root runs --best        # the best seed per row
    python examples/published_runs.py --root runs               # all 5 seeds per row
    python examples/published_runs.py --root runs --export policies
    python examples/published_runs.py --root runs --export policies --results results/policies

``--results`` writes result files by the leaderboard's protocol (``softarm evaluate
--benchmark``; the goal task's run on the held-out targets): with ``--export``, of every
exported policy, the number ``tests/agents/test_published_policies.py`` reproduces;
without it, of every run as soon as it is complete (a file already there is kept), so
a machine that loses its run folders keeps what they scored, and ``softarm leaderboard
--results`` ranks the rows from the files:

    python examples/published_runs.py --root runs --only sac@600k/tip/2 \
        --results results/leaderboard/submitted

The tip task has a second SAC row at 600k env steps (``sac@600k``, its runs in
``<root>/sac@600k/tip/seed_<n>``). Its runs also give the 300k row: a missing
``<root>/sac/tip/seed_<n>`` is the 600k run's checkpoint after 300k steps (``softarm
export-policy --env-steps 300000``), which is what a 300k run is before its last update.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from agents.registry import base_agent

BUDGETS = {
    "ppo": (1_000_000, "ppo_native8"),
    "sac": (300_000, "sac"),
    "sac@600k": (600_000, "sac"),
}
"""Row agent -> (env steps per run, shipped hyperparameter file), as published."""
TASKS = {
    "ppo": ("C", "S", "U", "tip"),
    "sac": ("C", "S", "U", "tip", "random"),
    "sac@600k": ("tip",),
}
SEEDS = {("sac", "random"): (1, 2, 3, 4, 5)}
"""Rows whose training seeds are not 0-4: the goal task's configuration was tuned on
seed 0 (results/tuning/sac_random), so its row leaves that seed out."""
SNAPSHOTS = {("sac", "tip"): "sac@600k"}
"""Rows whose missing runs are a longer row's runs at this row's budget."""
BEST_SEEDS = {
    ("ppo", "C"): 0,
    ("ppo", "S"): 1,
    ("ppo", "U"): 0,
    ("ppo", "tip"): 4,
    ("sac", "C"): 2,
    ("sac", "S"): 2,
    ("sac", "U"): 4,
    ("sac", "tip"): 1,
    ("sac", "random"): 3,
    ("sac@600k", "tip"): 4,
}
"""The published seed of each row: the filed run with the lowest final error
(``results/leaderboard/submitted``; ``examples/regenerate_board.py`` prints where a
row's best has moved), at 2026-12-18 with the rows' runs filed by then."""


def planned(best: bool) -> list[tuple[str, str, int]]:
    if best:
        return [(algo, task, seed) for (algo, task), seed in BEST_SEEDS.items()]
    return [
        (algo, task, seed)
        for algo in BUDGETS
        for task in TASKS[algo]
        for seed in SEEDS.get((algo, task), range(5))
    ]


def runnable(command: list[str]) -> list[str]:
    """``command`` with ``softarm`` taken from this interpreter's environment where it has
    one (``.venv/bin/python examples/...`` without the venv on PATH)."""
    beside = Path(sys.executable).with_name("softarm")
    return [str(beside), *command[1:]] if command[0] == "softarm" and beside.is_file() else command


def is_complete(folder: Path, timesteps: int) -> bool:
    """Whether ``folder`` holds a finished run asked for ``timesteps`` env steps (its
    ``budget.timesteps``; PPO stops at the end of the rollout that passes it, so its
    ``budget.env_steps`` is larger). A shorter finished run is continued: ``--resume``
    with the longer budget."""
    record = folder / "run.json"
    if not record.is_file():
        return False
    document = json.loads(record.read_text())
    asked = (document.get("budget") or {}).get("timesteps")
    return document.get("status") == "complete" and asked == timesteps


def train(root: Path, algo: str, task: str, seed: int, results: Path | None = None) -> None:
    """Train (or resume, or skip) one run; then, given ``results``, write its result file."""
    out = root / algo / task / f"seed_{seed}"
    if is_complete(out, BUDGETS[algo][0]):
        print(f"complete: {out}")
    elif (longer := SNAPSHOTS.get((algo, task))) is not None:
        # the longer run first, then its checkpoint at this budget
        train(root, longer, task, seed, results)
        source = root / longer / task / f"seed_{seed}"
        command = ["softarm", "export-policy", str(source), "--env-steps", str(BUDGETS[algo][0])]
        print(" ".join(command + ["--out", str(out)]), flush=True)
        subprocess.run(runnable([*command, "--out", str(out)]), check=True)
    else:
        _train(out, algo, task, seed)
    if (
        results is not None
        and not (results / algo / board_task(task) / f"{out.name}.json").exists()
    ):
        evaluate(out, results, agent=algo)


def _train(out: Path, algo: str, task: str, seed: int) -> None:
    timesteps, hyperparams = BUDGETS[algo]
    command = ["softarm", "train", "--algo", base_agent(algo), "--target", task]
    command += ["--seed", str(seed)]
    command += ["--timesteps", str(timesteps), "--n-envs", "8", "--vector", "native"]
    command += ["--hyperparams", hyperparams, "--out", str(out), "--no-progress"]
    resumable = (out / "model.zip").is_file() or any((out / "checkpoints").glob("*.zip"))
    if out.exists() and not resumable:
        command.append("--overwrite")  # started, but interrupted before its first checkpoint
    elif resumable:
        command.append("--resume")
    print(" ".join(command), flush=True)
    subprocess.run(runnable(command), check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=Path("runs"))
    parser.add_argument("--best", action="store_true", help="only the best seed of each row")
    parser.add_argument("--only", nargs="*", default=[], help="ALGO/TASK/SEED entries to run")
    parser.add_argument("--export", type=Path, help="publish the complete runs to this folder")
    parser.add_argument(
        "--results",
        type=Path,
        help="write result files here: of each run once complete, or with --export of the "
        "exported policies",
    )
    args = parser.parse_args()
    runs = planned(args.best)
    if args.only:
        runs = [run for run in runs if "/".join(map(str, run)) in set(args.only)]
    if args.export is None:
        for algo, task, seed in runs:
            train(args.root, algo, task, seed, args.results)
        return
    complete = [args.root / a / t / f"seed_{s}" for a, t, s in runs]
    complete = [
        f for f, (a, _, _) in zip(complete, runs, strict=True) if is_complete(f, BUDGETS[a][0])
    ]
    if not complete:
        raise SystemExit(f"no complete run below {args.root} to export")
    command = ["softarm", "export-policy", *map(str, complete), "--root", str(args.root)]
    subprocess.run(runnable([*command, "--out", str(args.export), "--overwrite"]), check=True)
    if args.results is not None:
        for folder in complete:
            evaluate(args.export / folder.relative_to(args.root), args.results)


def board_task(task: str) -> str:
    """The board's task of a run's training task: the goal task's row is its held-out
    targets."""
    return "heldout" if task == "random" else task


def evaluate(policy: Path, results: Path, agent: str | None = None) -> None:
    """Write the result file of the run ``policy`` (``<algo>/<task>/seed_<n>``) as a run
    of the row ``agent`` (default: its algorithm's)."""
    algo, task = policy.parts[-3], policy.parts[-2]
    command = ["softarm", "evaluate", "--agent", agent or algo, "--model", str(policy)]
    command += ["--benchmark", str(results), "--tasks", board_task(task)]
    print(" ".join(command), flush=True)
    subprocess.run(runnable(command), check=True)


if __name__ == "__main__":
    main()
