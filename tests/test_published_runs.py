"""examples/published_runs.py: which run folders count as finished runs of a row's budget
(the campaign skips them, ``--export`` publishes them)."""

from __future__ import annotations

import json
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_a_published_ppo_run_is_complete_at_its_rows_budget(
    example_script: Callable[[str], ModuleType],
) -> None:
    """PPO ends at the rollout past its budget (1,003,520 env steps for 1M): still the
    1M row's run, and no other budget's."""
    script = example_script("published_runs")
    [folder] = (ROOT / "policies" / "ppo" / "S").glob("seed_*")
    budget = json.loads((folder / "run.json").read_text())["budget"]
    assert budget["env_steps"] > budget["timesteps"] == script.BUDGETS["ppo"][0]
    assert script.is_complete(folder, script.BUDGETS["ppo"][0])
    assert not script.is_complete(folder, 2_000_000)


def test_a_300k_checkpoint_is_not_a_600k_run_and_a_running_run_is_no_run(
    tmp_path: Path, example_script: Callable[[str], ModuleType]
) -> None:
    script = example_script("published_runs")
    [folder] = (ROOT / "policies" / "sac" / "tip").glob("seed_*")
    assert script.is_complete(folder, script.BUDGETS["sac"][0])
    assert not script.is_complete(folder, script.BUDGETS["sac@600k"][0])
    running = tmp_path / "seed_0"
    shutil.copytree(folder, running)
    record = json.loads((running / "run.json").read_text())
    (running / "run.json").write_text(json.dumps({**record, "status": "running"}))
    assert not script.is_complete(running, script.BUDGETS["sac"][0])
    assert not script.is_complete(tmp_path / "missing", script.BUDGETS["sac"][0])


def test_softarm_runs_from_the_interpreters_environment_or_from_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, example_script: Callable[[str], ModuleType]
) -> None:
    """``.venv/bin/python examples/...`` with no venv on PATH runs the venv's
    ``softarm``; an interpreter with none beside it leaves the command to PATH, and other
    programs are left as they are."""
    script = example_script("published_runs")
    command = ["softarm", "leaderboard", "--out", "x"]
    venv = tmp_path / "venv" / "bin"
    venv.mkdir(parents=True)
    (venv / "softarm").write_text("#!/bin/sh\n")
    os.chmod(venv / "softarm", 0o755)
    monkeypatch.setattr(sys, "executable", str(venv / "python"))
    assert script.runnable(command) == [str(venv / "softarm"), "leaderboard", "--out", "x"]
    assert script.runnable(["python", "docs/gen/readme.py"]) == ["python", "docs/gen/readme.py"]
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    assert script.runnable(command) == command
