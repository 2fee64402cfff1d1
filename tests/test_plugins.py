"""Plugins: an installed entry point and ``softarm --plugin MODULE`` reach the registries
before the parser builds its choices; every task has its own Gymnasium id."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs
from agents.cli import main, plugin_modules
from agents.registry import AGENTS
from soft_shape_envs import plugins
from soft_shape_envs.plugins import PLUGIN_GROUP, PluginError, load_plugins
from soft_shape_envs.tasks import (
    ENV_ID,
    MAX_EPISODE_STEPS,
    TASKS,
    LetterTask,
    PointsTask,
    SamplerTask,
    TipTask,
    register_task,
    task_env_id,
)

AGENT_PLUGIN = """
from agents.registry import AgentSpec, register_agent
from agents.evaluation import ConstantAgent
import numpy as np

register_agent(
    AgentSpec("{name}", "{name}: a constant action from a plugin",
              lambda context: ConstantAgent(np.full(10, 0.1, np.float32)), None, "k")
)
"""


def write_module(folder: Path, name: str, source: str) -> None:
    (folder / f"{name}.py").write_text(textwrap.dedent(source))


def write_entry_point(folder: Path, dist: str, name: str, value: str) -> None:
    """An installed distribution's metadata, as pip lays it out: ``DIST.dist-info``."""
    info = folder / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{PLUGIN_GROUP}]\n{name} = {value}\n")


@pytest.fixture
def plugin_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A folder on ``sys.path`` for plugin modules; the registries, the plugin loader's
    once-per-process state and the imported modules are restored afterwards."""
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(plugins, "_entry_points_done", False)
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_LOADED", [])
    agents_before = dict(AGENTS)
    modules_before = set(sys.modules)
    yield tmp_path
    AGENTS.clear()
    AGENTS.update(agents_before)
    for name in set(sys.modules) - modules_before:
        if name.startswith("plugin_"):
            del sys.modules[name]


def test_an_entry_point_and_a_plugin_module_are_loaded_before_the_parser(
    plugin_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_module(plugin_dir, "plugin_installed", AGENT_PLUGIN.format(name="installed-agent"))
    write_entry_point(plugin_dir, "plugin_dist", "demo", "plugin_installed")
    write_module(plugin_dir, "plugin_local", AGENT_PLUGIN.format(name="local-agent"))

    with pytest.raises(SystemExit) as exit_info:
        main(["--plugin", "plugin_local", "evaluate", "--help"])
    assert exit_info.value.code == 0
    # whitespace dropped: argparse wraps lines, also after a hyphen ("installed- agent")
    help_text = "".join(capsys.readouterr().out.split())
    # the --agent choices list both: they were registered before the parser was built
    assert "installed-agent:aconstantactionfromaplugin" in help_text
    assert "local-agent:aconstantactionfromaplugin" in help_text

    # argparse accepts the plugin's agent; the run then stops at the unknown target
    assert main(["--plugin=plugin_local", "evaluate", "--agent", "local-agent", "--target", "W"])
    assert "--target must be" in capsys.readouterr().err


def test_load_plugins_returns_what_it_loaded_and_runs_entry_points_once(
    plugin_dir: Path,
) -> None:
    write_module(
        plugin_dir,
        "plugin_counted",
        """
        CALLS = []

        def register():
            CALLS.append(1)
        """,
    )
    write_module(plugin_dir, "plugin_other", "LOADED = True\n")
    write_entry_point(plugin_dir, "plugin_counted_dist", "counted", "plugin_counted:register")

    assert load_plugins(["plugin_other"]) == ["plugin_counted:register", "plugin_other"]
    assert load_plugins() == ["plugin_counted:register"]
    assert sys.modules["plugin_counted"].CALLS == [1]  # once per process
    assert sys.modules["plugin_other"].LOADED


def test_a_plugin_that_fails_to_import_is_named(
    plugin_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    write_module(plugin_dir, "plugin_broken", "raise RuntimeError('the lab server is down')\n")
    with pytest.raises(PluginError, match="plugin module 'plugin_broken'") as error:
        load_plugins(["plugin_broken"])
    assert "RuntimeError: the lab server is down" in str(error.value)
    assert isinstance(error.value.__cause__, RuntimeError)

    assert main(["--plugin", "plugin_missing", "evaluate", "--help"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softarm: error: plugin module 'plugin_missing' (--plugin)")
    assert "No module named 'plugin_missing'" in err


def test_a_broken_entry_point_is_named_with_its_group(plugin_dir: Path) -> None:
    write_entry_point(plugin_dir, "plugin_gone_dist", "gone", "plugin_gone")
    with pytest.raises(PluginError, match=f"entry point 'gone' of group '{PLUGIN_GROUP}'"):
        load_plugins()


def test_only_options_before_the_subcommand_name_plugins() -> None:
    argv = ["--plugin", "a", "--plugin=b", "evaluate", "--plugin", "c"]
    assert plugin_modules(argv) == ["a", "b"]
    assert plugin_modules(["evaluate", "--agent", "zero"]) == []


@pytest.mark.parametrize("name", list(TASKS))
def test_every_task_has_its_own_env_id(name: str) -> None:
    env_id = task_env_id(name)
    assert env_id == f"SoftArmShape{name[0].upper()}{name[1:]}-v0"
    spec, base = gym.spec(env_id), gym.spec(ENV_ID)
    assert spec.kwargs == {"target": name}
    assert spec.entry_point == base.entry_point
    assert spec.vector_entry_point == base.vector_entry_point
    assert spec.max_episode_steps == base.max_episode_steps == MAX_EPISODE_STEPS


def test_task_env_ids_follow_the_agreed_spelling() -> None:
    assert [task_env_id(n) for n in ("tip", "C", "random")] == [
        "SoftArmShapeTip-v0",
        "SoftArmShapeC-v0",
        "SoftArmShapeRandom-v0",
    ]
    assert soft_shape_envs.task_env_id is task_env_id


def test_a_task_env_id_makes_the_env_of_its_task() -> None:
    env = gym.make(task_env_id("C"), n_elements=10)
    reference = gym.make(ENV_ID, target="C", n_elements=10)
    try:
        obs, _ = env.reset(seed=0)
        expected, _ = reference.reset(seed=0)
        assert env.unwrapped.target.name == "C"
        assert obs["desired_goal"].shape == (15,)
        assert (obs["desired_goal"] == expected["desired_goal"]).all()
    finally:
        env.close()
        reference.close()


# -- the Extending page's task tutorial, followed literally from outside the repository --

ROOT = Path(__file__).resolve().parents[1]


def readme_task_module() -> str:
    """``my_tasks.py`` of the Extending page (``docs/extending.md`` shows it)."""
    return (ROOT / "docs" / "extending" / "my_tasks.py").read_text(encoding="utf-8")


def run_outside(folder: Path, *command: str) -> subprocess.CompletedProcess[str]:
    """``command`` in a fresh process started in ``folder`` (on the path, with this
    checkout behind it), as a user's shell would run it."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(ROOT)])}
    return subprocess.run(
        list(command), capture_output=True, text=True, cwd=folder, env=env, check=False
    )


STRAIGHT_M = {3: (0.0, 0.0, 0.6), 5: (0.0, 0.0, 1.0)}
"""Tracking points 3 and 5 of the straight arm at rest [m]."""


def test_a_task_from_the_readme_reaches_gym_make_and_softarm_evaluate(tmp_path: Path) -> None:
    (tmp_path / "my_tasks.py").write_text(readme_task_module(), encoding="utf-8")
    probe = """
import json, gymnasium as gym
import my_tasks
from soft_shape_envs import task_env_id
env = gym.make("SoftArmShape-v0", target="lean", n_elements=5)
obs, _ = env.reset(seed=0)
by_id = gym.make(task_env_id("lean"), n_elements=5)
hook = gym.make("SoftArmShape-v0", target="hook", n_elements=10)
from dataclasses import replace
drawn = replace(hook.unwrapped.task, fit=False).target(hook.unwrapped.settings, None)
print(json.dumps({
    "tracked": env.unwrapped.tracked_points, "desired": obs["desired_goal"].tolist(),
    "achieved": obs["achieved_goal"].tolist(), "id": task_env_id("lean"),
    "id_target": by_id.unwrapped.task.name, "spec_target": env.spec.kwargs["target"],
    "hook_points": hook.unwrapped.target.points_m.tolist(),
    "hook_drawn": drawn.points_m.tolist(),
}))
"""
    result = run_outside(tmp_path, sys.executable, "-c", probe)
    assert result.returncode == 0, result.stderr
    found = json.loads(result.stdout.strip().splitlines()[-1])
    lean = [[0.15, 0.0, 0.56], [0.35, 0.0, 0.90]]
    assert found["tracked"] == [3, 5] and found["id"] == "SoftArmShapeLean-v0"
    assert found["id_target"] == found["spec_target"] == "lean"
    np.testing.assert_allclose(found["desired"], np.ravel(lean), atol=1e-7)
    np.testing.assert_allclose(
        found["achieved"], np.ravel([STRAIGHT_M[3], STRAIGHT_M[5]]), atol=1e-7
    )
    # the hook is fitted by the shooting method: its steady state lies within 1 cm of
    # the drawn J, whose tip is at x = -0.5 / (pi / 2), z = 0.5 + 0.5 / (pi / 2)
    fitted, drawn = np.array(found["hook_points"]), np.array(found["hook_drawn"])
    np.testing.assert_allclose(drawn[-1], [-1 / np.pi, 0.0, 0.5 + 1 / np.pi], atol=0.01)
    assert np.linalg.norm(fitted - drawn, axis=1).mean() < 0.01

    script = Path(sys.executable).with_name("softarm")
    softarm = [str(script)] if script.exists() else [sys.executable, "-m", "agents.cli"]
    out = tmp_path / "lean.json"
    command = ["--plugin", "my_tasks", "evaluate", "--agent", "zero", "--target", "lean"]
    options = ["--n-elements", "5", "--max-steps", "3", "--json", str(out)]
    result = run_outside(tmp_path, *softarm, *command, *options)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("zero on lean: final error")
    document = json.loads(out.read_text())
    # the zero action keeps the arm straight: the error is the straight arm's
    expected = np.mean(
        [np.linalg.norm(np.subtract(STRAIGHT_M[p], q)) for p, q in zip((3, 5), lean, strict=True)]
    )
    assert document["task"] == "lean"
    assert document["final_error_m"] == pytest.approx(expected, abs=1e-6)  # 25.96 cm


# -- task kinds registered from Python ---------------------------------------------------


@pytest.fixture
def fresh_tasks() -> Iterator[None]:
    """Tasks registered in the test are removed again (the registry and Gymnasium's)."""
    tasks_before, ids_before = dict(TASKS), set(gym.registry)
    yield
    TASKS.clear()
    TASKS.update(tasks_before)
    for env_id in set(gym.registry) - ids_before:
        del gym.registry[env_id]


def _two_points(context: Any, rng: np.random.Generator) -> np.ndarray:
    """Points 2 and 5 of a random steady state (the env's generator draws the action)."""
    from soft_shape_envs.statics import steady_tracking_points

    action = rng.uniform(-0.2, 0.2, 10)
    points = steady_tracking_points(context.rod_config, action, context.max_torque_density)
    return points[[2, 5]]


def test_a_sampler_task_draws_from_the_envs_generator(fresh_tasks: None) -> None:
    register_task(
        SamplerTask(
            name="sampled", description="points 2 and 5", tracked_points=(2, 5), sample=_two_points
        )
    )
    env = gym.make(task_env_id("sampled"), n_elements=5)
    goals = [env.reset(seed=s)[0]["desired_goal"] for s in (3, 4, 3)]
    assert goals[0].shape == (6,)
    np.testing.assert_array_equal(goals[0], goals[2])  # the same seed, the same target
    assert np.abs(goals[0] - goals[1]).max() > 1e-3
    # the vector env draws sub-env i's target as the single env with seed s + i does
    vector = gym.make_vec(
        "SoftArmShape-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        target="sampled",
        n_elements=5,
    )
    batch, _ = vector.reset(seed=3)
    np.testing.assert_array_equal(batch["desired_goal"], np.stack(goals[:2]))
    assert vector.unwrapped.tracked_points == (2, 5)
    env.close()
    vector.close()


def test_a_tip_task_and_a_points_task_build_fixed_targets(fresh_tasks: None) -> None:
    register_task(TipTask(name="highTip", description="the tip up", point_m=(0.0, 0.1, 0.9)))
    register_task(
        PointsTask(name="mid", description="point 3", tracked_points=(3,), points_m=[[0, 0, 0.5]])
    )
    assert task_env_id("highTip") == "SoftArmShapeHighTip-v0"
    tip = gym.make("SoftArmShapeHighTip-v0", n_elements=5)
    mid = gym.make("SoftArmShape-v0", target="mid", n_elements=5)
    np.testing.assert_allclose(tip.reset(seed=0)[0]["desired_goal"], [0.0, 0.1, 0.9], atol=1e-7)
    obs, info = mid.reset(seed=0)
    assert info["tracking_error_m"] == pytest.approx(0.1, abs=1e-6)  # point 3 rests at 0.6
    tip.close()
    mid.close()


def test_bad_tasks_are_refused_with_the_reason(fresh_tasks: None) -> None:
    with pytest.raises(ValueError, match="task 'C' is already registered"):
        register_task(LetterTask(name="C", description="again"))
    with pytest.raises(ValueError, match="env id 'SoftArmShapeTip-v0' is already registered"):
        register_task(TipTask(name="Tip", description="tip's id, capitalised"))
    with pytest.raises(ValueError, match="task 'custom' is reserved"):
        register_task(PointsTask(name="custom", description="", points_m=np.zeros((5, 3))))
    with pytest.raises(ValueError, match="task name must be letters, digits or '_'"):
        PointsTask(name="my task", description="", points_m=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"points_m must be \(2, 3\) finite positions"):
        PointsTask(name="two", description="", tracked_points=(1, 5), points_m=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="tracked_points must be increasing"):
        PointsTask(name="base", description="", tracked_points=(0,), points_m=[[0, 0, 0]])
    with pytest.raises(TypeError, match="register_task takes a Task"):
        register_task("W")  # type: ignore[arg-type]
    assert "two" not in TASKS and "SoftArmShapeTwo-v0" not in gym.registry


def test_an_installed_plugins_task_is_found_by_gym_make_without_an_import(
    plugin_dir: Path, fresh_tasks: None
) -> None:
    write_module(
        plugin_dir,
        "plugin_tasks",
        """
        from soft_shape_envs import TipTask, register_task

        register_task(TipTask(name="lowTip", description="low", point_m=(0.0, 0.0, 0.5)))
        """,
    )
    write_entry_point(plugin_dir, "plugin_tasks_dist", "tasks", "plugin_tasks")
    assert "lowTip" not in TASKS
    env = gym.make("SoftArmShape-v0", target="lowTip", n_elements=5)  # loads the entry point
    np.testing.assert_allclose(env.reset(seed=0)[0]["desired_goal"], [0.0, 0.0, 0.5], atol=1e-7)
    env.close()
