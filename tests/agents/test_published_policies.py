"""The published policies in the repository reproduce the numbers the board publishes
for them (real physics, the board's protocol: 50 elements, 300 steps, reset seed 0)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.experiments.evaluate import evaluate_agent
from agents.experiments.result_files import board_env_kwargs, read_result
from agents.registry import make_agent
from soft_shape_envs.blas import numeric_platform
from soft_shape_envs.tasks import training_task

ROOT = Path(__file__).resolve().parents[2]
BOARD = ROOT / "results" / "leaderboard"


def require_its_platform(document: dict) -> None:
    """Skip unless this process runs on the platform the file was made on: episodes are
    bitwise equal only there (docs/protocol.md: PPO's final errors moved by up to a
    third between two CPUs' BLAS kernels). A file without a platform predates the
    record and counts as another platform."""
    recorded = document["provenance"].get("platform")
    if recorded != numeric_platform():
        pytest.skip(f"made on {recorded}, this machine is {numeric_platform()}: re-make it here")


STUDENTS = sorted((ROOT / "policies" / "distilled").glob("*.npz"))
"""The published distilled students (``softarm distill``, one per DAgger seed)."""


def test_every_published_student_has_its_result_files_and_a_board_run() -> None:
    assert len(STUDENTS) >= 5, f"fewer than 5 published students in {ROOT / 'policies'}"
    board = json.loads((BOARD / "leaderboard.json").read_text())
    for task in ("C", "S", "U", "heldout"):
        files = sorted((BOARD / "submitted" / "distilled" / task).glob("*.json"))
        assert [f.name for f in files] == [f"{s.name}.json" for s in STUDENTS]
        [row] = [r for r in board["rows"] if (r["task"], r["agent"]) == (task, "distilled")]
        assert row["runs"] == len(STUDENTS)


@pytest.mark.parametrize("student", STUDENTS, ids=lambda p: p.name)
def test_a_published_student_reproduces_its_board_episodes(student: Path) -> None:
    """Its C episode and the first 3 of its 20 held-out targets, bit for bit."""
    for task, count in (("C", 1), ("heldout", 3)):
        submitted = read_result(BOARD / "submitted" / "distilled" / task / f"{student.name}.json")
        require_its_platform(submitted)
        env_kwargs = board_env_kwargs(task, {})
        target = env_kwargs.pop("target")
        for episode in submitted["episodes"][:count]:
            evaluated = evaluate_agent("distilled", target, model=student, seed=episode["seed"],
                                       env_kwargs=env_kwargs)  # fmt: skip
            assert evaluated["final_error_m"] == episode["final_error_m"]
            assert evaluated["episodes_detail"][0]["errors_m"] == episode["errors_m"]


PUBLISHED = ROOT / "results" / "policies"
"""The result files of the published RL policies (``examples/published_runs.py
--results``), ``<algo>/<task>/seed_<n>.json``; the policies are ``policies/<algo>/<run
task>/seed_<n>/`` (the goal task's run is ``random``, its row the held-out targets)."""
RESULT_FILES = sorted(PUBLISHED.glob("*/*/seed_*.json"))


def test_every_published_result_file_records_the_platform_it_was_made_on() -> None:
    """So the bitwise checks below run wherever a file was made, and say why elsewhere."""
    files = [*RESULT_FILES, *(BOARD / "submitted" / "distilled").glob("*/*.json")]
    assert len(files) >= len(RESULT_FILES) + 4 * len(STUDENTS)
    for path in files:
        platform = read_result(path)["provenance"].get("platform")
        assert platform is not None and set(platform) == {"machine", "cpu", "blas"}, path


def test_every_published_rl_policy_has_its_result_file() -> None:
    assert RESULT_FILES, f"no published RL policy result file below {PUBLISHED}"
    folders = sorted((ROOT / "policies").glob("*/*/seed_*"))
    named = {
        (f.parts[-3], "heldout" if f.parts[-2] == "random" else f.parts[-2], f.name)
        for f in folders
    }
    assert named == {(p.parts[-3], p.parts[-2], p.stem) for p in RESULT_FILES}


@pytest.mark.parametrize("path", RESULT_FILES, ids=lambda p: "/".join(p.parts[-3:]))
def test_a_published_rl_policy_reproduces_its_result_file(path: Path) -> None:
    published = read_result(path)
    require_its_platform(published)
    algo, task, run = path.parts[-3], path.parts[-2], path.stem
    folder = ROOT / "policies" / algo / training_task(task) / run
    assert published["run"]["source"].endswith(f"policies/{algo}/{folder.parts[-2]}/{run}")
    episodes = published["episodes"][:3]  # the held-out row's first 3 of its 20 targets
    env_kwargs = board_env_kwargs(task, {})  # the board's: the held-out split for heldout
    target = env_kwargs.pop("target")
    for episode in episodes:
        evaluated = evaluate_agent(algo, target, model=folder, seed=episode["seed"],
                                   env_kwargs=env_kwargs)  # fmt: skip
        assert evaluated["final_error_m"] == episode["final_error_m"]
        assert evaluated["episodes_detail"][0]["errors_m"] == episode["errors_m"]


def test_a_policys_episode_does_not_depend_on_torchs_threads() -> None:
    """RLAgent predicts on one torch thread whatever the process set, so a file made in
    a fresh process reproduces inside a test suite that changed the thread count."""
    import torch

    [path] = (PUBLISHED / "sac" / "tip").glob("seed_*.json")
    published = read_result(path)
    require_its_platform(published)
    env_kwargs = board_env_kwargs("tip", {})
    target = env_kwargs.pop("target")
    policy = ROOT / "policies" / "sac" / "tip" / path.stem
    before = torch.get_num_threads()
    finals = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            evaluated = evaluate_agent("sac", target, model=policy, env_kwargs=env_kwargs)
            finals.append(evaluated["final_error_m"])
        # a prediction leaves the process's count as it found it (the physics' numba
        # threads may change torch's between steps, as they share the OpenMP runtime)
        agent = make_agent("sac", policy)
        observation = agent.observation_space.sample()
        torch.set_num_threads(2)
        agent.predict(observation, deterministic=True)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert finals == [published["summary"]["final_error_m"]] * 2
