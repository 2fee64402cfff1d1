"""The published policies in the repository reproduce the numbers the board publishes
for them (real physics, the board's protocol: 50 elements, 300 steps, reset seed 0)."""

from __future__ import annotations

import json
from pathlib import Path

from agents.experiments.evaluate import evaluate_agent
from agents.experiments.result_files import read_result

ROOT = Path(__file__).resolve().parents[2]
BOARD = ROOT / "results" / "leaderboard"


def test_the_published_distilled_policy_reproduces_its_board_row() -> None:
    submitted = read_result(BOARD / "submitted" / "distilled" / "C" / "distilled.npz.json")
    [episode] = submitted["episodes"]
    evaluated = evaluate_agent("distilled", "C", model=ROOT / "policies" / "distilled.npz",
                               seed=episode["seed"])  # fmt: skip
    assert evaluated["final_error_m"] == episode["final_error_m"]
    assert evaluated["episodes_detail"][0]["errors_m"] == episode["errors_m"]
    board = json.loads((BOARD / "leaderboard.json").read_text())
    [row] = [r for r in board["rows"] if (r["task"], r["agent"]) == ("C", "distilled")]
    assert row["final_error_m_iqm"] == episode["final_error_m"]
