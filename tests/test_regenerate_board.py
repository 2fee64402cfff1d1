"""examples/regenerate_board.py: the commands that remake the published board parse with
the current ``softarm``, and the best seed of a row is the filed run with the lowest
final error."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from agents.cli import build_parser


def test_every_softarm_step_is_a_valid_command_line(
    example_script: Callable[[str], ModuleType],
) -> None:
    script = example_script("regenerate_board")
    lines = [c for step in script.commands(Path("ident"), Path("sub"), Path("out")).values()
             for c in step]  # fmt: skip
    softarm = [line for line in lines if line[0] == "softarm"]
    assert [line[1] for line in softarm] == [
        "evaluate", "evaluate", "leaderboard", "board-page"
    ]  # fmt: skip
    for line in softarm:
        try:
            build_parser().parse_args(line[1:])
        except SystemExit:
            pytest.fail(f"softarm rejects {line}")
    leaderboard = softarm[2]
    seeds = leaderboard[leaderboard.index("--ident-seeds") + 1 :][:5]
    assert seeds == ["0", "1", "2", "3", "4"]
    # the fast tip agent runs on the strain models the leaderboard's identification makes
    assert [w for w in softarm[0] if w.endswith(".npz")] == [
        f"ident/models/strain_s{s}.npz" for s in range(5)
    ]


def _file(folder: Path, row: str, task: str, seed: int, error_m: float) -> None:
    path = folder / row / task / f"seed_{seed}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"summary": {"final_error_m": error_m}}))


def test_a_rows_best_seed_is_its_lowest_final_error(
    tmp_path: Path, example_script: Callable[[str], ModuleType]
) -> None:
    script = example_script("regenerate_board")
    _file(tmp_path, "ppo", "C", 0, 0.0078)
    _file(tmp_path, "ppo", "C", 3, 0.0053)
    _file(tmp_path, "ppo", "C", 4, 0.0110)
    _file(tmp_path, "sac@600k", "tip", 2, 0.0439)
    _file(tmp_path, "distilled", "C", 1, 0.0001)  # not an RL row
    assert script.best_seeds(tmp_path) == {
        ("ppo", "C"): (3, 0.0053),
        ("sac@600k", "tip"): (2, 0.0439),
    }
