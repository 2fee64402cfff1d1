"""``softarm export-minari``: the identification data and a Koopman-MPC agent's
closed-loop episodes as Minari datasets, loaded back with Minari itself."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.cli import main
from agents.koopman.edmd import KoopmanModel
from soft_shape_envs.collect import CollectionProtocol, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import load_split
from soft_shape_envs.layout import OBSERVATION_LAYOUT

minari = pytest.importorskip("minari")


@pytest.fixture()
def datasets_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(path))
    return path


@pytest.fixture(scope="module")
def identification(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("ident") / "piecewise"
    protocol = CollectionProtocol(
        kind="piecewise", amplitude_n_m_per_m=600.0, duration_s=0.2, n_train=2, n_val=1
    )
    collect(folder, RodConfig(n_elements=5), protocol, seed=7)
    return folder


def test_identification_round_trip_gives_back_the_suites_arrays(
    identification: Path, datasets_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["export-minari", "identification", "--data", str(identification)]
    assert main([*argv, "--dataset-id", "softarm/ident-test-v0"]) == 0
    assert "3 episodes, 60 steps" in capsys.readouterr().out
    dataset = minari.load_dataset("softarm/ident-test-v0")
    trajectories = load_split(identification, "train") + load_split(identification, "val")
    episodes = list(dataset.iterate_episodes())
    assert len(episodes) == len(trajectories) == 3
    layout = OBSERVATION_LAYOUT
    for episode, trajectory in zip(episodes, trajectories, strict=True):
        observations = np.asarray(episode.observations["observation"], np.float64)
        np.testing.assert_array_equal(episode.actions, trajectory.actions)
        np.testing.assert_array_equal(layout.positions(observations), trajectory.positions_m)
        np.testing.assert_array_equal(layout.orientations(observations), trajectory.orientations)
        velocities = observations[:, layout.slices["velocities"]].reshape(-1, 6, 3)
        np.testing.assert_array_equal(velocities, trajectory.velocities_m_per_s)
        assert episode.truncations[-1] and not episode.terminations.any()
        assert set(episode.infos) >= {"tracking_error_m", "reward_tracking", "reward_ctrl"}
    metadata = list(dataset.storage.get_episode_metadata(range(3)))
    assert [m["seed"] for m in metadata] == [7, 7, 7]
    # the recovered env is the collection's arm: the replay is the recorded episode
    env = dataset.recover_environment()
    assert env.unwrapped.rod_config.n_elements == 5
    obs, _ = env.reset(seed=7)
    for action in episodes[0].actions[:5]:
        obs, *_ = env.step(action)
    np.testing.assert_array_equal(obs["observation"], episodes[0].observations["observation"][5])
    # an existing id is refused, not overwritten
    assert main([*argv, "--dataset-id", "softarm/ident-test-v0"]) == 2
    assert "exists locally" in capsys.readouterr().err


def test_koopman_mpc_episodes_record_the_goal_task_and_its_seeds(
    small_arm_strain_model: KoopmanModel, tmp_path: Path, datasets_path: Path
) -> None:
    model_path = tmp_path / "strain.npz"
    small_arm_strain_model.save(model_path)
    argv = ["export-minari", "controller", "--agent", "koopman-mpc-strain", "--model"]
    options = ["--episodes", "2", "--seed", "5", "--env", "n_elements=20"]
    assert main([*argv, str(model_path), *options, "--env", "max_episode_steps=15",
                 "--dataset-id", "softarm/mpc-test-v0"]) == 0  # fmt: skip
    dataset = minari.load_dataset("softarm/mpc-test-v0")
    assert dataset.total_episodes == 2 and dataset.total_steps == 30
    metadata = list(dataset.storage.get_episode_metadata([0, 1]))
    assert [m["seed"] for m in metadata] == [5, 6]
    env = dataset.recover_environment()
    assert env.spec.kwargs["random_target_split"] == "train"
    for seed, episode in zip((5, 6), dataset.iterate_episodes(), strict=True):
        obs, _ = env.reset(seed=seed)  # the training split's target of that seed
        np.testing.assert_array_equal(episode.observations["desired_goal"][0], obs["desired_goal"])
        errors = np.asarray(episode.infos["tracking_error_m"])
        assert errors[-1] < errors[0]  # the expert moves toward the goal
    assert dataset.storage.metadata["algorithm_name"] == "koopman-mpc-strain"
