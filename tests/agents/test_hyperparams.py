"""The hyperparameter files: what they resolve to, checked against SB3 itself."""

from __future__ import annotations

import importlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agents.rl.hyperparams import (
    TASKS,
    algo_kwargs,
    check_hyperparams,
    hyperparams_digest,
    hyperparams_path,
    load_hyperparams,
    normalize_kwargs,
    recorded_form,
    resolve_entry,
    resolve_hyperparams,
    zoo_entry,
)
from agents.rl.zoo import expression, parse_override
from soft_shape_envs.tasks import task_env_id

RESOLVED_FILE = Path(__file__).parent / "data" / "resolved_hyperparams.json"
"""The SB3 and VecNormalize arguments every shipped file resolved to at 27fbab2 (before
the files became RL Zoo files), and the digest of the hyperparameters a run records
(``run.json``, leaderboard rows): written by the loader of that commit."""
SHIPPED = {"ppo": ("ppo", "ppo_native8"), "sac": ("sac",), "td3": ("td3",)}


def plain(value: Any) -> Any:
    """SB3 arguments as JSON: classes by name, action noise by its mean and sigma."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if hasattr(value, "_mu") and hasattr(value, "_sigma"):
        return {
            "noise": type(value).__name__,
            "mean": np.asarray(value._mu).tolist(),
            "sigma": np.asarray(value._sigma).tolist(),
        }
    return value


def resolved(algo: str, name: str, task: str) -> dict[str, Any]:
    hyperparams = load_hyperparams(task, resolve_hyperparams(name), None, algo)
    return {
        "sb3": plain(algo_kwargs(algo, hyperparams, task == "random", n_actions=10)),
        "normalize": plain(normalize_kwargs(hyperparams)),
        "recorded_sha256": hyperparams_digest(hyperparams),  # run.json, leaderboard rows
    }


def all_resolved() -> dict[str, Any]:
    return {
        f"{name}/{task}": resolved(algo, name, task)
        for algo, names in SHIPPED.items()
        for name in names
        for task in TASKS
    }


def test_every_shipped_file_resolves_to_the_arguments_it_resolved_to_before() -> None:
    expected = json.loads(RESOLVED_FILE.read_text(encoding="utf-8"))
    actual = all_resolved()
    assert sorted(actual) == sorted(expected)
    for key in expected:
        assert actual[key] == expected[key], key


if __name__ == "__main__":  # regenerate (only when a changed default is the point)
    RESOLVED_FILE.write_text(json.dumps(all_resolved(), indent=1, sort_keys=True) + "\n")


# -- RL Zoo's own files and syntax ---------------------------------------------------------

ZOO_SPEC = importlib.util.find_spec("rl_zoo3")  # found, not imported (see rl_zoo_evaluates)
assert ZOO_SPEC is not None and ZOO_SPEC.origin is not None, "rl_zoo3 is in [dev]"
ZOO_FILES = Path(ZOO_SPEC.origin).parent / "hyperparams"


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_every_entry_of_rl_zoos_own_files_passes_unless_it_wraps_the_env(algo: str) -> None:
    """RL Zoo's shipped hyperparameters (schedules, tuple train_freq, SAC's
    use_sde_at_warmup, OU noise, policy_kwargs strings, normalize strings) are valid SB3
    settings: the loader takes them all, refusing only env wrappers it cannot apply."""
    document = yaml.safe_load((ZOO_FILES / f"{algo}.yml").read_text(encoding="utf-8"))
    accepted, wrapped = 0, 0
    for env_id, entry in document.items():
        entry = {**entry, "policy": "MultiInputPolicy"}  # theirs: flat observations
        if entry.get("env_wrapper"):
            with pytest.raises(ValueError, match="does not apply RL Zoo's env_wrapper"):
                recorded_form(entry, env_id)
            wrapped += 1
            continue
        recorded, _ = recorded_form(entry, env_id)
        check_hyperparams(recorded, env_id, algo)
        kwargs = algo_kwargs(algo, recorded, goal_task=False, n_actions=3)
        for key in ("learning_rate", "clip_range"):
            if isinstance(entry.get(key), str):  # lin_<x>: SB3's linear schedule to 0
                initial = float(entry[key].split("_")[1])
                assert kwargs[key](1.0) == pytest.approx(initial)
                assert kwargs[key](0.5) == pytest.approx(initial / 2)
        if entry.get("noise_type"):
            assert kwargs["action_noise"]._sigma.shape == (3,)
        accepted += 1
    assert accepted >= {"ppo": 30, "sac": 23, "td3": 21}[algo]
    assert wrapped == {"ppo": 14, "sac": 3, "td3": 0}[algo]


SAC_SETTINGS = {
    "target_update_interval": 2,
    "use_sde_at_warmup": True,
    "use_sde": True,
    "target_entropy": "auto",
    "train_freq": [1, "episode"],
    "learning_rate": "lin_3e-4",
}


def test_sac_settings_the_old_copy_rejected_build_a_real_sac() -> None:
    """Valid SB3 settings the hand-kept copy rejected reach SAC's constructor."""
    from stable_baselines3 import SAC

    from agents.rl.envs import make_env

    hyperparams = load_hyperparams("C", None, {**SAC_SETTINGS, "buffer_size": 64}, "sac")
    kwargs = algo_kwargs("sac", hyperparams, goal_task=False, n_actions=10)
    assert kwargs["train_freq"] == (1, "episode")
    env = make_env("C", {"n_elements": 5, "max_episode_steps": 4})
    model = SAC("MultiInputPolicy", env, device="cpu", **kwargs)
    assert model.target_update_interval == 2 and model.use_sde_at_warmup
    assert model.train_freq.frequency == 1 and model.train_freq.unit.value == "episode"
    assert model.lr_schedule(1.0) == pytest.approx(3e-4)
    assert model.lr_schedule(0.25) == pytest.approx(7.5e-5)
    env.close()


@pytest.mark.parametrize("n_actions", [4, 10])
def test_td3_action_noise_is_sized_from_the_action_space(n_actions: int) -> None:
    hyperparams = load_hyperparams("C", None, None, "td3")
    noise = algo_kwargs("td3", hyperparams, goal_task=False, n_actions=n_actions)["action_noise"]
    assert noise._sigma.tolist() == [0.1] * n_actions
    assert noise._mu.tolist() == [0.0] * n_actions


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"n_epochs": 3}, "unknown SAC hyperparameter 'n_epochs'"),
        ({"learning_rate": "3e-4"}, r"learning_rate must be a number or lin_.*YAML 1.1"),
        ({"learning_rate": "lin_x"}, "learning_rate must be a number or lin_"),
        ({"train_freq": [1, 2]}, r"train_freq must be an integer or a list \[int, str\]"),
        ({"use_sde_at_warmup": "yes"}, "use_sde_at_warmup must be true or false"),
        ({"batch_size": 0}, "batch_size must be >= 1"),
        ({"seed": 3}, "seed is set by the training run"),
        ({"policy_kwargs": "dict(net_arch=[8], activation_fn=nn.Mish)"}, "nn.Mish"),
        ({"policy_kwargs": "dict(net_arch=__import__('os').getcwd())"}, "does not evaluate"),
        ({"policy_kwargs": {"net_arch": {"pi": [8], "vf": [8]}}}, r"dict\(pi=\[..\], qf="),
        ({"policy_kwargs": {"n_critics": "two"}}, "n_critics must be an integer"),
        ({"normalize": {"norm_ob": True}}, "unknown normalize key 'norm_ob'"),
        ({"replay_buffer_class": "DictReplayBuffer"}, "must be HerReplayBuffer or null"),
        ({"replay_buffer_kwargs": {"n_sampled_goals": 4}}, "must be HerReplayBuffer"),
        ({"noise_type": "pink"}, "noise_type must be one of"),
        ({"policy": "MlpPolicy"}, "policy must be MultiInputPolicy"),
        ({"env_wrapper": "gymnasium.wrappers.TimeLimit"}, "does not apply RL Zoo's env_wrapper"),
        ({"n_timesteps": 1.5}, "n_timesteps must be a whole number"),
    ],
)
def test_bad_settings_raise_value_error_naming_them(overrides: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        load_hyperparams("C", None, overrides, "sac")


def test_an_entry_gives_the_run_its_budget_envs_and_env_kwargs() -> None:
    entry = resolve_entry("random", hyperparams_path("sac"), {"n_envs": 2}, "sac")
    assert (entry.n_timesteps, entry.n_envs) == (300_000, 2)
    assert entry.env_kwargs == {"random_target_split": "train"}
    assert entry.hyperparams["her"] == {"n_sampled_goal": 4, "goal_selection_strategy": "future"}


RL_ZOO_EVAL = """
import json, sys
from rl_zoo3 import exp_manager  # RL Zoo's namespace: nn, th, HerReplayBuffer, ...

def plain(value):
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(item) for item in value]
    if isinstance(value, type):
        return value.__module__ + "." + value.__qualname__
    return value

texts = json.load(sys.stdin)
print(json.dumps([plain(eval(text, vars(exp_manager))) for text in texts]))
"""


def rl_zoo_evaluates(texts: list[str]) -> list[Any]:
    """RL Zoo's own reading of its string values (its ``eval`` in its module's namespace),
    in a subprocess: importing rl_zoo3 patches Gymnasium's ``TimeLimit`` process-wide."""
    done = subprocess.run(
        [sys.executable, "-c", RL_ZOO_EVAL],
        input=json.dumps(texts),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return list(json.loads(done.stdout))


def test_zoo_entries_round_trip_and_read_as_rl_zoo_reads_them() -> None:
    """Every shipped entry, and the entry ``best.yml`` would write for it, holds strings
    that RL Zoo's ``eval`` turns into the SB3 arguments softarm resolves."""
    texts, expected = [], []
    for algo, names in SHIPPED.items():
        for name in names:
            document = yaml.safe_load(resolve_hyperparams(name).read_text(encoding="utf-8"))
            for task in TASKS:
                entry = resolve_entry(task, resolve_hyperparams(name), None, algo)
                zoo = zoo_entry(
                    entry.hyperparams, entry.n_timesteps, entry.n_envs, entry.env_kwargs
                )
                recorded, run = recorded_form(zoo, name)
                assert recorded == entry.hyperparams
                assert run == {
                    "n_timesteps": entry.n_timesteps,
                    "n_envs": entry.n_envs,
                    "env_kwargs": entry.env_kwargs,
                }
                ours = algo_kwargs(algo, recorded, task == "random", n_actions=10)
                for source in (document[task_env_id(task)], zoo):
                    texts.append(source["policy_kwargs"])
                    expected.append(plain(ours["policy_kwargs"]))
                    if "replay_buffer_class" in source:
                        texts.append(source["replay_buffer_class"])
                        expected.append(plain(ours["replay_buffer_class"]))
    assert rl_zoo_evaluates(texts) == expected


@pytest.mark.parametrize(
    ("item", "key", "value"),
    [
        ("learning_rate=lin_3e-4", "learning_rate", "lin_3e-4"),
        ("learning_rate:0.001", "learning_rate", 0.001),
        ("ent_coef=auto", "ent_coef", "auto"),
        ("train_freq=(1, 'episode')", "train_freq", (1, "episode")),
        ("policy_kwargs=dict(net_arch=[64, 64])", "policy_kwargs", {"net_arch": [64, 64]}),
        (
            "policy_kwargs:dict(activation_fn=nn.ReLU)",
            "policy_kwargs",
            "dict(activation_fn=nn.ReLU)",
        ),
        ("replay_buffer_class=HerReplayBuffer", "replay_buffer_class", "HerReplayBuffer"),
        ("normalize=False", "normalize", False),
    ],
)
def test_overrides_are_read_as_rl_zoo_reads_them(item: str, key: str, value: Any) -> None:
    parsed = parse_override(item)
    assert parsed == (key, value)
    with pytest.raises(ValueError, match="no KEY=VALUE override"):
        parse_override("learning_rate")


def test_an_override_naming_a_class_resolves_like_the_file_form() -> None:
    recorded, _ = recorded_form(
        dict([parse_override("policy_kwargs=dict(net_arch=[8], activation_fn=nn.ReLU)")]), "cli"
    )
    assert recorded["policy_kwargs"] == {"net_arch": [8], "activation_fn": "relu"}
    recorded, _ = recorded_form(
        dict([parse_override("replay_buffer_class=HerReplayBuffer")]), "cli"
    )
    assert recorded["her"] is True
    assert expression({"net_arch": [8], "a": (1,)}) == "dict(net_arch=[8], a=(1,))"


def test_cli_overrides_reach_the_recorded_hyperparameters() -> None:
    from agents.cli.rl import hyperparams_arguments

    chosen = hyperparams_arguments(["ppo_native8", "n_epochs=3", "learning_rate=lin_1.0e-3"])
    assert chosen["hyperparams_path"] == hyperparams_path("ppo").with_name("ppo_native8.yml")
    recorded = load_hyperparams("C", chosen["hyperparams_path"], chosen["hyperparams"], "ppo")
    assert recorded["n_epochs"] == 3 and recorded["learning_rate"] == "lin_1.0e-3"
    assert recorded["n_steps"] == 512  # the file's other values stay
    with pytest.raises(ValueError, match="one file"):
        hyperparams_arguments(["ppo", "sac"])


# -- former names ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("module", "name", "current"),
    [
        ("agents.rl", "PPOAgent", "RLAgent"),
        ("agents.rl", "PPOModelError", "RLRunError"),
        ("agents.rl.agent", "PPOAgent", "RLAgent"),
        ("agents.rl.run", "PPOModelError", "RLRunError"),
    ],
)
def test_former_names_still_work_and_warn(module: str, name: str, current: str) -> None:
    imported = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=f"{name} is deprecated; use {current}"):
        value = getattr(imported, name)
    assert value is getattr(imported, current)


def test_former_hyperparameter_names_still_work_and_warn() -> None:
    from agents.rl import hyperparams as module

    with pytest.warns(DeprecationWarning, match="HYPERPARAMS_PATH is deprecated"):
        assert module.HYPERPARAMS_PATH == hyperparams_path("ppo")
    with pytest.warns(DeprecationWarning, match="ppo_kwargs is deprecated"):
        ppo_kwargs = module.ppo_kwargs
    recorded = load_hyperparams("C")
    assert ppo_kwargs(recorded) == algo_kwargs("ppo", recorded, goal_task=False)
    with pytest.raises(AttributeError):
        module._INT_KEYS  # noqa: B018 - the dead copies are gone
