"""Plugins: an installed entry point and ``softarm --plugin MODULE`` reach the registries
before the parser builds its choices; every task has its own Gymnasium id."""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import pytest

import soft_shape_envs
from agents.cli import main, plugin_modules
from agents.registry import AGENTS
from soft_shape_envs import plugins
from soft_shape_envs.plugins import PLUGIN_GROUP, PluginError, load_plugins
from soft_shape_envs.tasks import ENV_ID, MAX_EPISODE_STEPS, TASKS, task_env_id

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
    help_text = " ".join(capsys.readouterr().out.split())
    # the --agent choices list both: they were registered before the parser was built
    assert "installed-agent: a constant action from a plugin" in help_text
    assert "local-agent: a constant action from a plugin" in help_text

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
