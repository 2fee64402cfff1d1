"""The robustness grid: every cell evaluated once on the perturbed arm, tables and a
heat map from the cell files, and a resumed grid that recomputes nothing finished."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from agents.experiments.robustness import (
    PERTURBATIONS,
    AgentEntry,
    grid_tasks,
    run_robustness,
)
from agents.koopman.edmd import KoopmanModel

GRID = {name: PERTURBATIONS[name] for name in ("nominal", "payload 0.2 kg", "delay 3")}


class CountingExecutor(ThreadPoolExecutor):
    """A real executor that counts the jobs it ran."""

    def __init__(self) -> None:
        super().__init__(max_workers=1)
        self.jobs = 0

    def submit(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        self.jobs += 1
        return super().submit(*args, **kwargs)


def test_grid_tasks_are_the_benchmark_tasks_and_20_heldout_targets_on_the_nominal_arm():
    tasks = grid_tasks()
    assert list(tasks)[:4] == ["tip", "C", "S", "U"]
    heldout = [name for name in tasks if name.startswith("heldout-")]
    assert heldout == [f"heldout-{i:03d}" for i in range(0, 200, 10)]
    assert tasks["tip"] == "tip"
    for name in ("C", *heldout):
        assert np.asarray(tasks[name]).shape == (5, 3)


def test_robustness_grid_writes_every_cell_and_resumes(tmp_path: Path, arm_model: KoopmanModel):
    model = tmp_path / "koopman.npz"
    arm_model.save(model)
    agents = [AgentEntry("koopman-mpc", str(model)), AgentEntry("zero"), AgentEntry("random")]
    kwargs = {"n_elements": 5, "max_episode_steps": 30}
    first = CountingExecutor()
    document = run_robustness(
        tmp_path / "grid", agents, GRID, n_heldout=2, env_kwargs=kwargs, executor=first
    )
    n_tasks = 4 + 2
    assert first.jobs == len(agents) * n_tasks
    assert len(document["rows"]) == len(agents) * n_tasks * len(GRID)
    cells = {(c["agent"], c["task"], c["perturbation"]): c for c in document["rows"]}
    for cell in cells.values():
        assert cell["episodes"] == 1 and cell["diverged"] == 0
        assert 0.0 <= cell["success_rate"] <= 1.0
    # the perturbation reached the arm: the zero action sags under gravity and a payload
    assert cells["zero", "C", "payload 0.2 kg"]["final_error_m"] != pytest.approx(
        cells["zero", "C", "nominal"]["final_error_m"], abs=1e-6
    )
    # a 3-step delay leaves the zero agent where it was (zero is zero, late or not)
    assert cells["zero", "C", "delay 3"]["final_error_m"] == pytest.approx(
        cells["zero", "C", "nominal"]["final_error_m"], abs=1e-12
    )
    out = tmp_path / "grid"
    for name in ("robustness.md", "robustness.csv", "robustness.json", "robustness.png"):
        assert (out / name).is_file(), name
    markdown = (out / "robustness.md").read_text()
    assert "## koopman-mpc (koopman.npz)" in markdown and "| held-out (2) |" in markdown
    assert len((out / "robustness.csv").read_text().splitlines()) == 1 + len(document["rows"])

    # interrupted: one cell lost; the resumed grid runs its job only, other files unchanged
    lost = next((out / "cells" / "random").rglob("*.json"))
    kept = next((out / "cells" / "zero").rglob("*.json"))
    kept_text = kept.read_text()
    lost.unlink()
    second = CountingExecutor()
    again = run_robustness(out, agents, GRID, n_heldout=2, env_kwargs=kwargs, executor=second)
    assert second.jobs == 1
    assert kept.read_text() == kept_text and lost.is_file()

    def results(rows: list) -> list:  # all but the wall time of predict
        return [{k: v for k, v in row.items() if k != "control_ms_median"} for row in rows]

    assert results(json.loads(json.dumps(again["rows"]))) == results(document["rows"])

    # a cell computed with other agent settings (older defaults) is recomputed
    stale = next((out / "cells" / "koopman-mpc").rglob("*.json"))
    cell = json.loads(stale.read_text())
    assert cell["agent_settings"]["horizon"] == 25  # MPCSettings, recorded
    cell["agent_settings"]["horizon"] = 10
    stale.write_text(json.dumps(cell))
    third = CountingExecutor()
    run_robustness(out, agents, GRID, n_heldout=2, env_kwargs=kwargs, executor=third)
    assert third.jobs == 1
    assert json.loads(stale.read_text())["agent_settings"]["horizon"] == 25


def test_robustness_rejects_unregistered_agents(tmp_path: Path):
    with pytest.raises(ValueError, match="unknown agent 'dqn'"):
        run_robustness(tmp_path, [AgentEntry("dqn")], GRID, n_heldout=1)
    with pytest.raises(ValueError, match="needs a model file"):
        run_robustness(tmp_path, [AgentEntry("koopman-mpc")], GRID, n_heldout=1)


def test_an_rl_agent_is_evaluated_with_its_run_of_each_task(tmp_path: Path) -> None:
    """An RL row uses ``root/<task>/seed_<s>``; a task with no run is left out ("-")."""
    from agents.rl import train_ppo

    root = tmp_path / "ppo"
    env_kwargs = {"n_elements": 5, "max_episode_steps": 10}
    tiny = {"n_steps": 16, "batch_size": 16, "n_epochs": 1, "policy_kwargs": {"net_arch": [8]}}
    train_ppo(
        "C", 16, 3, 1, root / "C" / "seed_3", hyperparams=tiny, env_kwargs=env_kwargs,
        progress_bar=False, eval_freq=16,
    )  # fmt: skip
    agents = [AgentEntry("ppo", str(root), seed=3), AgentEntry("zero")]
    grid = {"nominal": {}, "delay 1": PERTURBATIONS["delay 1"]}
    document = run_robustness(
        tmp_path / "grid", agents, grid, n_heldout=1, env_kwargs=env_kwargs,
        executor=CountingExecutor(), plots=False,
    )  # fmt: skip
    ppo_cells = [c for c in document["rows"] if c["agent"] == "ppo"]
    assert {(c["task"], c["run"]) for c in ppo_cells} == {("C", "ppo-seed_3")}
    assert {c["source"] for c in ppo_cells} == {str(root / "C" / "seed_3")}
    assert len(ppo_cells) == 2 and all(c["episodes"] == 1 for c in ppo_cells)
    markdown = (tmp_path / "grid" / "robustness.md").read_text()
    section = markdown.split("## ppo (ppo-seed_3)")[1].split("## zero")[0]
    assert "| C | " in section and "| tip | - | - |" in section
    [record] = document["runs"]  # what the row evaluated, from the run's run.json
    assert (record["task"], record["n_envs"], record["timesteps"]) == ("C", 1, 16)
    assert f"- C: `{root / 'C' / 'seed_3'}`" in section
    assert f"(sha256 {record['hyperparams_sha256'][:12]}), 1 arms, 16 env steps" in section
    # a run retrained in its folder is evaluated again; an unchanged one is not
    cell = tmp_path / "grid" / "cells" / "ppo" / "ppo-seed_3" / "C" / "nominal.json"
    recorded = json.loads(cell.read_text())["agent_settings"]["model_sha256"]
    rerun = dict(executor=CountingExecutor(), plots=False, n_heldout=1, env_kwargs=env_kwargs)
    run_robustness(tmp_path / "grid", agents, grid, **rerun)  # type: ignore[arg-type]
    assert json.loads(cell.read_text())["agent_settings"]["model_sha256"] == recorded
    assert rerun["executor"].jobs == 0  # type: ignore[attr-defined]
    train_ppo(
        "C", 16, 4, 1, root / "C" / "seed_3", hyperparams=tiny, env_kwargs=env_kwargs,
        progress_bar=False, eval_freq=16, overwrite=True,
    )  # fmt: skip
    run_robustness(tmp_path / "grid", agents, grid, **rerun)  # type: ignore[arg-type]
    assert rerun["executor"].jobs == 1  # type: ignore[attr-defined]  (ppo on C only)
    assert json.loads(cell.read_text())["agent_settings"]["model_sha256"] != recorded
    # a row whose tasks trained with different configurations says so
    train_ppo(
        "U", 16, 3, 1, root / "U" / "seed_3", hyperparams={**tiny, "n_epochs": 2},
        env_kwargs=env_kwargs, progress_bar=False, eval_freq=16,
    )  # fmt: skip
    document = run_robustness(tmp_path / "grid", agents, grid, **rerun)  # type: ignore[arg-type]
    assert [r["task"] for r in document["runs"]] == ["C", "U"]
    markdown = (tmp_path / "grid" / "robustness.md").read_text()
    assert "These runs trained with 2 different configurations." in markdown
    with pytest.raises(ValueError, match="a ppo run, listed as sac"):
        run_robustness(tmp_path / "g2", [AgentEntry("sac", str(root), seed=3)], grid, n_heldout=1)


def test_the_robustness_command_takes_the_leaderboards_agent_options(
    tmp_path: Path, arm_model: KoopmanModel, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--koopman-model`` (fixed and adaptive, named by the lift) and the baselines by
    default; the old ``--rl-root ALGO=DIR`` form is refused with the new spelling."""
    from agents.cli import main

    model = tmp_path / "koopman.npz"
    arm_model.save(model)
    argv = ["robustness", "--out", str(tmp_path / "grid"), "--koopman-model", str(model)]
    argv += ["--heldout", "1", "--perturbations", "nominal", "--n-elements", "5"]
    argv += ["--max-steps", "10"]
    assert main(argv) == 0
    document = json.loads((tmp_path / "grid" / "robustness.json").read_text())
    agents = [(a["name"], a["run"]) for a in document["config"]["agents"]]
    assert agents == [
        ("koopman-mpc", "koopman.npz"),
        ("koopman-mpc-adaptive", "koopman.npz"),
        ("zero", "-"),
        ("random", "-"),
    ]
    assert len(document["rows"]) == 4 * 5  # 4 agents x (tip, C, S, U, 1 held-out) x nominal
    capsys.readouterr()
    assert main([*argv, "--rl-root", f"ppo={tmp_path}"]) == 2
    assert f"use --agent ppo={tmp_path}" in capsys.readouterr().err


def test_the_grid_tells_an_mpc_agent_each_cells_sensor_noise(
    tmp_path: Path, arm_model: KoopmanModel
):
    """A noise cell's MPC agent runs its Kalman filter told that cell's noise (and
    records it); a nominal cell's is told none; a resumed grid finds both current."""
    model = tmp_path / "koopman.npz"
    arm_model.save(model)
    agents = [AgentEntry("koopman-mpc", str(model))]
    grid = {name: PERTURBATIONS[name] for name in ("nominal", "noise 1 mm")}
    kwargs = {"n_elements": 5, "max_episode_steps": 20}
    document = run_robustness(
        tmp_path / "grid", agents, grid, n_heldout=0, env_kwargs=kwargs, executor=CountingExecutor()
    )
    settings = {(c["task"], c["perturbation"]): c["agent_settings"] for c in document["rows"]}
    assert settings["C", "noise 1 mm"]["observation_noise_std"] == 1e-3
    assert "observation_noise_std" not in settings["C", "nominal"]
    again = CountingExecutor()
    run_robustness(tmp_path / "grid", agents, grid, n_heldout=0, env_kwargs=kwargs, executor=again)
    assert again.jobs == 0
