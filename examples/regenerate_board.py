"""Regenerate the published leaderboard on this machine, every row evaluated here (resumable).

The board's rows must be measured on one platform (docs/protocol.md): this script makes
every file the board reads, in order, then the board itself.

1. The identification seeds: the Koopman lifts' datasets and models under
   ``--ident-root`` (collected and fitted unless cached; the leaderboard reuses them).
2. The submitted rows whose runs are models made here: the fast tip agent on the strain
   models of step 1, and the distilled students (``policies/distilled/s*.npz``), each
   re-evaluated into ``--results`` by ``softarm evaluate --benchmark``.
3. ``softarm leaderboard`` with the identification seeds, the baselines and the
   submitted result files (the RL rows' runs, filed by ``examples/published_runs.py``).
4. The page's screenshot (``softarm board-page --screenshot``) and the README's
   headline block (``docs/gen/readme.py``).
5. The best seed of each RL row, from the filed result files, against
   ``examples/published_runs.py``'s ``BEST_SEEDS`` (printed; the published policies are
   those seeds').

Run it with no RL training beside it: the board's ``control_ms`` columns time each
agent's step on this machine. It runs with one BLAS thread (``OPENBLAS_NUM_THREADS``,
unless set): the identification fits' last bits depend on the thread count (here,
fits with 1 and 2 threads differ by up to 4e-13 in a strain model's entries and 4e-9
in the paper lift's).

    python examples/regenerate_board.py                # all of it
    python examples/regenerate_board.py --from 3       # from the leaderboard on
    python examples/regenerate_board.py --dry-run      # print the commands
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

if __name__ == "__main__":
    # One BLAS thread, as the Makefile's targets run (before numpy loads; the commands
    # inherit it): the identification fits' last bits depend on the thread count, so
    # the models, and the episodes on them, are bitwise the published ones only with it.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from published_runs import BEST_SEEDS, BUDGETS, board_task, runnable  # noqa: E402

SUBMITTED = Path("results/leaderboard/submitted")
ROBUSTNESS = "results/robustness/robustness.json"
IDENT_SEEDS = (0, 1, 2, 3, 4)


def commands(ident_root: Path, results: Path, out: Path) -> dict[int, list[list[str]]]:
    """Steps 2-4 as the command lines they run (step 1 is a library call)."""
    strain = [str(ident_root / "models" / f"strain_s{s}.npz") for s in IDENT_SEEDS]
    students = sorted(str(p) for p in Path("policies/distilled").glob("s*.npz"))
    evaluate = ["softarm", "evaluate", "--benchmark", str(results)]
    return {
        2: [
            [*evaluate, "--agent", "koopman-mpc-strain-fast", "--model", *strain, "--tasks", "tip"],
            [*evaluate, "--agent", "distilled", "--model", *students, "--tasks", "C,S,U,heldout"],
        ],
        3: [
            ["softarm", "leaderboard", "--out", str(out), "--ident-root", str(ident_root)]
            + ["--ident-seeds", *map(str, IDENT_SEEDS), "--agent", "zero", "--agent", "random"]
            + ["--results", str(results), "--robustness", ROBUSTNESS]
        ],
        4: [
            ["softarm", "board-page", str(out / "leaderboard.json")]
            + ["--robustness", ROBUSTNESS]
            + ["--screenshot", str(out / "leaderboard.png"), "--window", "1600x2400"]
            + ["--view", "open=tip:koopman-mpc-strain-fast"],
            [sys.executable, "docs/gen/readme.py"],
        ],
    }


def identify(ident_root: Path) -> None:
    """Step 1: collect and fit every identification seed's datasets and models."""
    from agents.experiments.identification_seeds import identification_choices

    identification_choices(ident_root, IDENT_SEEDS, progress=True)


def best_seeds(results: Path) -> dict[tuple[str, str], tuple[int, float]]:
    """Each filed RL row's (:data:`published_runs.BUDGETS`) seed with the lowest final
    error [m] (its mean over the run's episodes), from its result files."""
    best: dict[tuple[str, str], tuple[int, float]] = {}
    for row in BUDGETS:
        for path in sorted((results / row).glob("*/seed_*.json")):
            document = json.loads(path.read_text())
            task = path.parent.name
            seed = int(path.stem.removeprefix("seed_"))
            error = float(document["summary"]["final_error_m"])
            if (row, task) not in best or error < best[row, task][1]:
                best[row, task] = (seed, error)
    return best


def report_best_seeds(results: Path) -> None:
    """Step 5: print where a row's best filed seed is not its published one."""
    published = {(row, board_task(task)): seed for (row, task), seed in BEST_SEEDS.items()}
    moved = 0
    for key, (seed, error) in sorted(best_seeds(results).items()):
        mark = "" if published.get(key) == seed else f"  (published: {published.get(key)})"
        moved += bool(mark)
        print(f"best {key[0]}/{key[1]}: seed {seed}, {100 * error:.2f} cm{mark}")
    if moved:
        print(
            f"{moved} rows' best seeds moved: update BEST_SEEDS, then publish them with "
            "python examples/published_runs.py --root RUNS --best --export policies "
            "--results results/policies"
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ident-root", type=Path, default=Path("ident"))
    parser.add_argument("--results", type=Path, default=SUBMITTED)
    parser.add_argument("--out", type=Path, default=Path("results/leaderboard"))
    parser.add_argument("--from", dest="first", type=int, default=1, choices=range(1, 6))
    parser.add_argument("--dry-run", action="store_true", help="print the commands only")
    args = parser.parse_args(argv)
    steps = commands(args.ident_root, args.results, args.out)
    for step in range(args.first, 6):
        start = time.perf_counter()
        if step == 1:
            print(f"step 1: identification seeds into {args.ident_root}", flush=True)
            if not args.dry_run:
                identify(args.ident_root)
        elif step == 5:
            report_best_seeds(args.results)
        for command in steps.get(step, []):
            print(f"step {step}: {shlex.join(command)}", flush=True)
            if not args.dry_run:
                subprocess.run(runnable(command), check=True)
        if not args.dry_run:
            print(f"step {step} done in {time.perf_counter() - start:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
