"""An agent from code outside the repository, as the Extending page's tutorial says:
a module in a temporary folder calls ``register_agent`` (editing no file of ours), and
``softarm --plugin MOD leaderboard`` ranks it and ``softarm --plugin MOD robustness``
evaluates it, next to the built-in agents, on the real (5-element) arm (the module and
its runs: the ``plugin`` fixture of ``conftest.py``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from agents.cli import main
from agents.registry import AgentChoice, AgentSpec, find_runs

SMALL = ["--n-elements", "5", "--max-steps", "10"]


def test_a_plugin_agent_gets_leaderboard_rows(plugin: Path) -> None:
    out = plugin / "board"
    argv = ["--plugin", "plugin_board_agents", "leaderboard", "--out", str(out)]
    argv += ["--agent", "plugin-hold", "--agent", "zero", "--rl-root", str(plugin / "runs")]
    argv += ["--agent", "plugin-policy", "--tasks", "C", *SMALL]
    assert main(argv) == 0
    document = json.loads((out / "leaderboard.json").read_text())
    rows = {row["agent"]: row for row in document["rows"]}
    assert list(rows) == ["zero", "plugin-hold", "plugin-policy"]  # registry order
    assert rows["plugin-policy"]["runs"] == 2  # seeds 0 and 1; seed 2 has no policy.json
    runs = {r["run"]: r for r in document["runs"] if r["agent"] == "plugin-policy"}
    assert sorted(runs) == ["seed_0", "seed_1"]
    # seed 0 is the zero action: the same final error as the zero agent, to the bit
    zero = rows["zero"]["final_error_m"]
    assert runs["seed_0"]["summary"]["final_error_m"] == zero
    assert runs["seed_1"]["summary"]["final_error_m"] != pytest.approx(zero, abs=1e-4)
    assert rows["plugin-hold"]["final_error_m"] != pytest.approx(zero, abs=1e-4)
    markdown = (out / "leaderboard.md").read_text()
    assert "| C | plugin-policy |" in markdown and "| C | plugin-hold |" in markdown
    # the same seeds by the shared option
    assert main([*argv, "--run-seeds", "1", "--out", str(plugin / "b1")]) == 0
    one = json.loads((plugin / "b1" / "leaderboard.json").read_text())
    assert [r["run"] for r in one["runs"] if r["agent"] == "plugin-policy"] == ["seed_1"]


def test_a_plugin_agent_gets_robustness_cells(plugin: Path) -> None:
    out = plugin / "grid"
    argv = ["--plugin", "plugin_board_agents", "robustness", "--out", str(out)]
    argv += ["--agent", "plugin-hold", "--agent", f"plugin-policy={plugin / 'runs'}"]
    argv += ["--agent", "zero", "--heldout", "1", "--perturbations", "nominal,delay 1", *SMALL]
    assert main(argv) == 0
    document = json.loads((out / "robustness.json").read_text())
    cells = {(c["agent"], c["run"], c["task"], c["perturbation"]): c for c in document["rows"]}
    tasks = ["tip", "C", "S", "U", "heldout-000"]
    for task in tasks:  # an agent that needs nothing: every task, every perturbation
        assert ("plugin-hold", "-", task, "delay 1") in cells
    policy = sorted(k for k in cells if k[0] == "plugin-policy")
    assert policy == [  # its runs exist for C only: one row per seed
        ("plugin-policy", f"plugin-policy-seed_{s}", "C", p)
        for s in (0, 1)
        for p in ("delay 1", "nominal")
    ]
    seed_0 = cells["plugin-policy", "plugin-policy-seed_0", "C", "nominal"]
    assert seed_0["final_error_m"] == cells["zero", "-", "C", "nominal"]["final_error_m"]
    assert len(document["rows"]) == 2 * len(tasks) * 2 + 4
    markdown = (out / "robustness.md").read_text()
    assert "## plugin-policy (plugin-policy-seed_1)" in markdown
    assert "## plugin-hold" in markdown and "| tip | - | - |" in markdown  # policy: no tip


def test_find_runs_reads_every_documented_source(plugin: Path) -> None:
    """A root, the agent's folder, a folder of seeds and one run folder give the same
    runs; an unfinished seed is never one."""
    import importlib

    import agents.registry

    importlib.import_module("plugin_board_agents")  # what --plugin does
    root = plugin / "runs"
    seeds = [root / "plugin-policy" / "C" / f"seed_{s}" for s in (0, 1)]
    for source in (root, root / "plugin-policy", root / "plugin-policy" / "C"):
        assert find_runs(source, "plugin-policy", "C") == seeds
    assert find_runs(root, "plugin-policy", "C", seeds=[1]) == seeds[1:]
    assert find_runs(root, "plugin-policy", "U") == []
    assert find_runs(seeds[0], "plugin-policy", "U") == [seeds[0]]  # one run: any task
    # a labelled row reads its own NAME@LABEL/ folder below a root, else its agent's
    assert find_runs(root, "plugin-policy@long", "C") == seeds
    shutil.copytree(seeds[1], root / "plugin-policy@long" / "C" / "seed_1")
    assert find_runs(root, "plugin-policy@long", "C") == [
        root / "plugin-policy@long" / "C" / "seed_1"
    ]
    assert find_runs(root, "plugin-policy", "C") == seeds
    with pytest.raises(ValueError, match="not a run-folder agent .it needs nothing."):
        find_runs(root, "zero", "C")
    with pytest.raises(ValueError, match="needs a run folder: --agent plugin-policy=PATH"):
        AgentChoice("plugin-policy").check()
    with pytest.raises(FileNotFoundError, match="no such model file"):
        AgentChoice("koopman-mpc", plugin / "missing.npz").check()
    with pytest.raises(ValueError, match="needs must be one of"):
        AgentSpec("bad", "", agents.registry._zero, "a dataset", "k")  # type: ignore[arg-type]
