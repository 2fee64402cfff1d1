"""SB3 PPO baseline: training through the CLI, run folder, RLAgent load/predict."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agents.cli import main
from agents.rl import (
    MODEL_FILE,
    RUN_FILE,
    VECNORMALIZE_FILE,
    RLAgent,
    RLRunError,
    hyperparams_path,
    load_hyperparams,
    make_env,
    train_rl,
)

torch.set_num_threads(1)

ENV_KWARGS = {"n_elements": 5, "max_episode_steps": 16}
TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}


def write_tiny_hyperparams(path: Path) -> Path:
    path.write_text(json.dumps({"default": TINY}))  # JSON is YAML
    return path


def train_tiny(
    out: Path, seed: int = 0, target: str = "C", timesteps: int = 64, **options: Any
) -> Path:
    return train_rl(
        "ppo",
        target,
        timesteps,
        seed,
        1,
        out,
        hyperparams=TINY,
        env_kwargs=ENV_KWARGS,
        progress_bar=False,
        **{"eval_freq": 32, "checkpoint_freq": 64, **options},
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_tiny(tmp_path_factory.mktemp("ppo") / "run")


@pytest.fixture(scope="module")
def observations() -> list[dict[str, np.ndarray]]:
    """Three different observations of the C task (rest, after two actions)."""
    env = make_env("C", ENV_KWARGS)
    obs, _ = env.reset(seed=0)
    collected = [obs]
    for value in (0.5, -0.5):
        obs, *_ = env.step(np.full(10, value, np.float32))
        collected.append(obs)
    env.close()
    return collected


def stack(observations: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.stack([o[key] for o in observations]) for key in observations[0]}


# -- training ------------------------------------------------------------------------------


def test_train_ppo_cli_with_two_envs_writes_model_vecnormalize_and_run_json(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    argv = ["train-ppo", "--target", "C", "--timesteps", "128", "--seed", "3"]
    argv += ["--n-envs", "2", "--vector", "subproc", "--out", str(out)]
    argv += ["--n-elements", "5", "--max-steps", "16"]
    argv += ["--hyperparams", str(write_tiny_hyperparams(tmp_path / "tiny.yml"))]
    argv += ["--eval-freq", "64", "--checkpoint-freq", "64", "--no-progress"]
    assert main(argv) == 0

    for name in (MODEL_FILE, VECNORMALIZE_FILE, RUN_FILE, "best/model.zip", "evaluations.npz"):
        assert (out / name).is_file(), name
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    assert list((out / "checkpoints").glob("ppo_*_steps.zip"))
    run = json.loads((out / RUN_FILE).read_text())
    assert run["format"] == "softarm-rl-run" and run["status"] == "complete"
    assert run["seed"] == 3
    assert run["config"]["vec_env"] == "SubprocVecEnv" and run["config"]["n_envs"] == 2
    assert run["config"]["env_kwargs"] == ENV_KWARGS
    assert run["config"]["hyperparams"]["n_steps"] == 32
    assert run["budget"] == {"timesteps": 128, "env_steps": 128}
    assert run["wall_clock_s"] > 0 and run["env_steps_per_s"] > 0
    assert {"python", "stable-baselines3", "torch", "gymnasium"} <= set(run["versions"])
    assert run["commit"]
    curve = run["learning_curve"]
    assert [point["env_steps"] for point in curve] == [64, 128]
    assert all(0.0 < point["final_error_m"] < 2.0 for point in curve)
    # the final point of the curve is the project's evaluator on the saved model
    assert curve[-1]["final"] is True
    assert curve[-1]["final_error_m"] == run["final_evaluation"]["final_error_m"]


def test_train_cli_takes_its_budget_and_envs_from_the_file_and_overrides(
    tmp_path: Path,
) -> None:
    """RL Zoo's keys set the run (n_timesteps, n_envs); --hyperparams KEY=VALUE overrides
    the file's entry, values read as RL Zoo reads them (a schedule, a policy string)."""
    path = tmp_path / "zoo.yml"
    entry = {"policy": "MultiInputPolicy", "n_timesteps": 64, "n_envs": 2, **TINY}
    path.write_text(json.dumps({"SoftArmShapeC-v0": entry}))
    out = tmp_path / "run"
    argv = ["train", "--algo", "ppo", "--target", "C", "--out", str(out), "--no-progress"]
    argv += ["--n-elements", "5", "--max-steps", "16", "--eval-freq", "32"]
    argv += ["--hyperparams", str(path), "learning_rate=lin_1.0e-3"]
    argv += ["policy_kwargs=dict(activation_fn=nn.ReLU)"]
    assert main(argv) == 0
    run = json.loads((out / RUN_FILE).read_text())
    assert run["budget"] == {"timesteps": 64, "env_steps": 64}
    assert run["config"]["n_envs"] == 2
    assert run["config"]["hyperparams"]["learning_rate"] == "lin_1.0e-3"
    assert run["config"]["hyperparams"]["policy_kwargs"] == {
        "net_arch": [16],
        "activation_fn": "relu",
    }
    model = RLAgent.load(out).model
    assert model.lr_schedule(1.0) == pytest.approx(1e-3)
    assert model.lr_schedule(0.5) == pytest.approx(5e-4)
    assert model.policy_kwargs["activation_fn"] is torch.nn.ReLU
    # --resume keeps the run's own envs even if the file now says otherwise
    path.write_text(json.dumps({"SoftArmShapeC-v0": {**entry, "n_envs": 1}}))
    assert main([*argv, "--resume", "--timesteps", "128"]) == 0
    run = json.loads((out / RUN_FILE).read_text())
    assert run["config"]["n_envs"] == 2 and run["budget"]["env_steps"] == 128


def test_training_is_reproducible_from_its_seed(run_dir: Path, tmp_path: Path) -> None:
    again = train_tiny(tmp_path / "again")
    first, second = RLAgent.load(run_dir), RLAgent.load(again)
    for a, b in zip(
        first.model.policy.state_dict().values(),
        second.model.policy.state_dict().values(),
        strict=True,
    ):
        assert torch.equal(a, b)

    def curve(run: Path) -> list[dict]:  # all but the wall-clock of each point
        points = json.loads((run / RUN_FILE).read_text())["learning_curve"]
        assert all(p["wall_clock_s"] > 0 for p in points)
        return [{k: v for k, v in p.items() if k != "wall_clock_s"} for p in points]

    assert curve(again) == curve(run_dir)


def test_train_ppo_refuses_to_overwrite_a_model(run_dir: Path) -> None:
    with pytest.raises(ValueError, match="already holds a trained model"):
        train_tiny(run_dir)


def test_resume_continues_a_complete_run_to_the_new_budget(tmp_path: Path) -> None:
    out = train_tiny(tmp_path / "run")
    first = json.loads((out / RUN_FILE).read_text())
    first_weights = [t.clone() for t in RLAgent.load(out).model.policy.state_dict().values()]

    train_tiny(out, timesteps=128, resume=True)

    run = json.loads((out / RUN_FILE).read_text())
    assert run["status"] == "complete"
    assert run["budget"] == {"timesteps": 128, "env_steps": 128}
    assert [p["env_steps"] for p in run["learning_curve"]] == [32, 64, 96, 128]
    assert run["learning_curve"][:2] == [
        {k: v for k, v in p.items() if k != "final"} for p in first["learning_curve"]
    ]
    assert [p.get("final", False) for p in run["learning_curve"]] == [False] * 3 + [True]
    assert run["resumed"][0]["from_env_steps"] == 64 and run["resumed"][0]["from"] == MODEL_FILE
    assert run["wall_clock_s"] > first["wall_clock_s"]
    assert run["created_utc"] == first["created_utc"] and run["seed"] == 0
    agent = RLAgent.load(out)
    assert agent.model.num_timesteps == 128
    changed = [
        not torch.equal(a, b)
        for a, b in zip(first_weights, agent.model.policy.state_dict().values(), strict=True)
    ]
    assert any(changed)
    with np.load(out / "evaluations.npz") as saved:
        assert saved["timesteps"].tolist() == [32, 64, 96, 128]


def test_resume_after_an_interruption_starts_from_the_newest_checkpoint(tmp_path: Path) -> None:
    out = train_tiny(tmp_path / "run", timesteps=96, checkpoint_freq=32)
    # an interrupted run: no final model, the record still says running
    (out / MODEL_FILE).unlink()
    run = json.loads((out / RUN_FILE).read_text())
    (out / RUN_FILE).write_text(json.dumps({**run, "status": "running"}))

    train_tiny(out, timesteps=128, checkpoint_freq=32, resume=True)

    run = json.loads((out / RUN_FILE).read_text())
    assert run["resumed"][0] == {
        **run["resumed"][0],
        "from_env_steps": 96,
        "from": "checkpoints/ppo_96_steps.zip",
    }
    assert run["budget"]["env_steps"] == 128 and run["status"] == "complete"


def test_resume_refuses_a_call_that_does_not_match_the_run(run_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="seed 0, not 1"):
        train_tiny(run_dir, seed=1, timesteps=128, resume=True)
    with pytest.raises(ValueError, match="another target"):
        train_tiny(run_dir, target="S", timesteps=128, resume=True)
    with pytest.raises(ValueError, match="already trained for 64 env steps"):
        train_tiny(run_dir, timesteps=64, resume=True)
    with pytest.raises(RLRunError, match="missing run record"):
        train_tiny(tmp_path / "nothing", timesteps=128, resume=True)


# -- hyperparameters -----------------------------------------------------------------------


def test_shipped_hyperparams_are_the_measured_defaults() -> None:
    from soft_shape_envs.tasks import TASK_NAMES  # the built-in tasks the file ships

    for task in TASK_NAMES:
        params = load_hyperparams(task)
        assert params["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "vf": [256, 256]}
        assert params["policy_kwargs"]["log_std_init"] == -1.0
        assert (params["n_steps"], params["batch_size"], params["n_epochs"]) == (1024, 256, 10)
        assert params["learning_rate"] == pytest.approx(3e-4)
        assert params["gamma"] == pytest.approx(0.99)
        assert params["normalize"]["norm_obs"] and params["normalize"]["norm_reward"]


def test_overrides_merge_into_nested_hyperparams() -> None:
    params = load_hyperparams("C", hyperparams_path("ppo"), {"policy_kwargs": {"net_arch": [16]}})
    assert params["policy_kwargs"] == {
        "net_arch": [16],
        "log_std_init": -1.0,
        "activation_fn": "tanh",
    }


@pytest.mark.parametrize(
    ("document", "match"),
    [
        ({"default": {"n_step": 10}}, "n_step"),
        ({"default": {"learning_rate": "3e-4"}}, "learning_rate must be a number"),
        ({"default": {"batch_size": 0}}, "batch_size must be >= 1"),
        ({"default": {"policy_kwargs": {"activation_fn": "nn.ReLU"}}}, "activation_fn"),
        ({"T": {}}, "unknown task"),
    ],
)
def test_bad_hyperparams_raise_value_error_naming_them(
    tmp_path: Path, document: dict[str, Any], match: str
) -> None:
    path = tmp_path / "bad.yml"
    path.write_text(json.dumps(document))
    with pytest.raises(ValueError, match=match):
        load_hyperparams("C", path)


# -- RLAgent ------------------------------------------------------------------------------


def test_save_load_round_trip_gives_identical_deterministic_actions(
    run_dir: Path, tmp_path: Path, observations: list[dict[str, np.ndarray]]
) -> None:
    agent = RLAgent.load(run_dir)
    agent.save(tmp_path / "copy")
    reloaded = RLAgent.load(tmp_path / "copy")
    for obs in observations:
        a, _ = agent.predict(obs, deterministic=True)
        b, _ = reloaded.predict(obs, deterministic=True)
        np.testing.assert_array_equal(a, b)
    # and the same as SB3's own pipeline: VecNormalize.normalize_obs, then model.predict
    with open(run_dir / VECNORMALIZE_FILE, "rb") as handle:
        normalizer = pickle.load(handle)
    expected, _ = agent.model.predict(normalizer.normalize_obs(observations[1]), deterministic=True)
    np.testing.assert_array_equal(agent.predict(observations[1], deterministic=True)[0], expected)


def test_predict_single_and_batched_observations(
    run_dir: Path, observations: list[dict[str, np.ndarray]]
) -> None:
    agent = RLAgent.load(run_dir)
    singles = [agent.predict(obs, deterministic=True)[0] for obs in observations]
    assert singles[0].shape == (10,) and singles[0].dtype == np.float32
    batched, state = agent.predict(
        stack(observations), episode_start=np.ones(3, bool), deterministic=True
    )
    assert state is None
    assert batched.shape == (3, 10)
    np.testing.assert_allclose(batched, np.stack(singles), atol=1e-6)
    assert not np.allclose(singles[0], singles[1])  # the normalised inputs differ
    sampled, _ = agent.predict(stack(observations), deterministic=False)
    assert sampled.shape == (3, 10) and np.all(np.abs(sampled) <= 1.0)


def test_predict_rejects_observations_of_another_task(
    run_dir: Path, observations: list[dict[str, np.ndarray]]
) -> None:
    agent = RLAgent.load(run_dir)
    tip_like = dict(observations[0], desired_goal=np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="desired_goal"):
        agent.predict(tip_like)
    with pytest.raises(TypeError, match="Dict observation"):
        agent.predict(observations[0]["observation"])  # type: ignore[arg-type]


def test_missing_or_corrupt_model_folder_raises_a_clear_error(
    run_dir: Path, tmp_path: Path
) -> None:
    with pytest.raises(RLRunError, match="folder not found"):
        RLAgent.load(tmp_path / "nowhere")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RLRunError, match=r"model\.zip: missing"):
        RLAgent.load(empty)

    corrupt_model = tmp_path / "corrupt_model"
    RLAgent.load(run_dir).save(corrupt_model)
    data = (corrupt_model / MODEL_FILE).read_bytes()
    (corrupt_model / MODEL_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(RLRunError, match=r"model\.zip: corrupt"):
        RLAgent.load(corrupt_model)

    corrupt_stats = tmp_path / "corrupt_stats"
    RLAgent.load(run_dir).save(corrupt_stats)
    (corrupt_stats / VECNORMALIZE_FILE).write_bytes(b"not a pickle")
    with pytest.raises(RLRunError, match=r"vecnormalize\.pkl: corrupt"):
        RLAgent.load(corrupt_stats)
    assert issubclass(RLRunError, ValueError)


def test_run_folders_written_before_sac_and_td3_still_load(run_dir: Path, tmp_path: Path) -> None:
    """A record of the former format (``softarm-ppo-run``, no ``config.algo``) is a
    PPO run."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    record = json.loads((old / RUN_FILE).read_text())
    record["format"] = "softarm-ppo-run"
    del record["config"]["algo"]
    (old / RUN_FILE).write_text(json.dumps(record))
    agent = RLAgent.load(old)
    assert type(agent.model).__name__ == "PPO" and isinstance(agent, RLAgent)
    record["format"] = "softarm-other-run"
    (old / RUN_FILE).write_text(json.dumps(record))
    with pytest.raises(RLRunError, match="not a softarm-rl-run record"):
        RLAgent.load(old)


def test_softarm_evaluate_runs_a_trained_ppo_run(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "evaluate.json"
    argv = ["evaluate", "--agent", "ppo", "--model", str(run_dir), "--target", "C"]
    argv += ["--n-elements", "5", "--max-steps", "16", "--json", str(out)]
    assert main(argv) == 0
    document = json.loads(out.read_text())
    agent = RLAgent.load(run_dir)
    env = make_env("C", ENV_KWARGS)
    from agents.evaluation import evaluate

    [record] = evaluate(agent, env, seeds=[0])
    env.close()
    assert document["agent"] == "ppo" and document["episodes_detail"][0]["steps"] == 16
    assert document["final_error_m"] == pytest.approx(record.final_error_m, rel=1e-12)


def test_ppo_reduces_the_tracking_error_on_a_tiny_tip_task(tmp_path: Path) -> None:
    tip_target = (0.3, 0.0, 0.9)  # 0.32 m from the tip at rest
    out = train_rl(
        "ppo",
        "tip",
        6144,
        0,
        4,
        tmp_path / "tip",
        hyperparams={
            "n_steps": 64,
            "batch_size": 64,
            "n_epochs": 4,
            "learning_rate": 1e-3,
            "policy_kwargs": {"net_arch": [32]},
        },
        env_kwargs={"n_elements": 5, "max_episode_steps": 32, "tip_target": tip_target},
        progress_bar=False,
        eval_freq=1024,
        checkpoint_freq=100_000,
    )
    curve = [
        point["final_error_m"]
        for point in json.loads((out / RUN_FILE).read_text())["learning_curve"]
    ]
    rest_distance_m = float(np.linalg.norm(np.subtract(tip_target, (0.0, 0.0, 1.0))))
    assert curve[0] > 0.9 * rest_distance_m  # untrained: the arm barely moves
    assert curve[-1] < 0.65 * rest_distance_m  # measured: 0.33 m -> 0.17 m in 6k steps
