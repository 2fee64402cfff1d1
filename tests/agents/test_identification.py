"""fit_model for both lifts on real (tiny) PyElastica data, and the strain agent closing
the loop on the real arm with and without its disturbance estimate."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.evaluation import evaluate
from agents.identification import fit_model
from agents.koopman.validation import validate
from agents.mpc.agent import load_agent
from agents.mpc.strain_agent import STRAIN_DISTURBANCE_GAIN, StrainKoopmanMPCAgent
from soft_shape_envs.collect import CollectionProtocol, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import DatasetError, load_split
from soft_shape_envs.statics import steady_tracking_points

ROD = RodConfig(n_elements=10, damping_model="uniform")  # settles in about 1.5 s
PROTOCOL = CollectionProtocol(
    kind="piecewise", amplitude_n_m_per_m=150.0, duration_s=3.0, n_train=8, n_val=1
)
TARGET_ACTION = np.array([0.1, -0.05, 0.08, 0.0, 0.05, 0.05, 0.1, -0.05, 0.0, 0.1])
"""A reachable shape: its steady state moves the tip 27 cm."""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("identification") / "data"
    collect(folder, ROD, PROTOCOL, seed=0)
    return folder


@pytest.fixture(scope="module")
def strain_model_path(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("models") / "strain.npz"
    fit_model([dataset], "strain").save(path)
    return path


@pytest.mark.parametrize(("lift", "n_features"), [("paper", 47), ("strain", 77)])
def test_fit_model_fits_each_lift_better_than_standing_still(
    dataset: Path, lift: str, n_features: int
) -> None:
    model = fit_model([dataset], lift)
    assert model.n_features == n_features and model.metadata["lift"] == lift
    assert model.metadata["dataset"]["samples"] == 8 * 300
    assert model.max_torque_density == 1000.0
    assert model.metadata["fit_residual_rms_m"] < 1e-3
    validation = load_split(dataset, "val")
    report = validate(model, validation)
    standing_still_m = np.mean(
        [np.sqrt(np.mean((t.outputs() - t.outputs()[0]) ** 2, axis=1)).mean() for t in validation]
    )  # 6.4 cm on this data; the models: 1.9-2.1 cm
    assert report["max_mean_rmse_m"] < 0.5 * standing_still_m


def test_fit_model_refuses_datasets_of_different_rods(dataset: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    short = CollectionProtocol(kind="piecewise", duration_s=0.2, n_train=1, n_val=0)
    collect(other, RodConfig(n_elements=5), short, seed=0)
    with pytest.raises(DatasetError, match="share the rod config"):
        fit_model([dataset, other], "paper")
    with pytest.raises(ValueError, match="unknown lift 'sine'"):
        fit_model([dataset], "sine")


@pytest.mark.parametrize(("gain", "max_final_error_m"), [(0.0, None), (None, 5e-5)])
def test_strain_agent_closes_the_loop_on_the_real_arm(
    strain_model_path: Path, gain: float | None, max_final_error_m: float | None
) -> None:
    target = steady_tracking_points(ROD, TARGET_ACTION, 1000.0)[1:]
    env = gym.make("SoftArmShape-v0", target=target, rod_config=ROD, max_episode_steps=150)
    # the disturbance estimate alone (a filter would slow this 1.5 s episode)
    overrides: dict = {"observation_filter_gain": 1.0}
    if gain is not None:
        overrides["disturbance_gain"] = gain
    agent = load_agent(strain_model_path, max_torque_density=1000.0, **overrides)
    assert isinstance(agent, StrainKoopmanMPCAgent)
    assert agent.disturbance_gain == (STRAIN_DISTURBANCE_GAIN if gain is None else gain)
    [record] = evaluate(agent, env, seeds=[0])
    env.close()
    assert record.error_at_0p5s_m < 1e-3  # 27 cm of tip motion within 0.5 s, both ways
    if max_final_error_m is None:
        # the model's steady state is off: without the estimate the loop settles
        # 0.18 mm away; with it, 0.007 mm (measured)
        assert record.final_error_m > 1e-4
    else:
        assert record.final_error_m < max_final_error_m
    assert agent.stats["failures"] == 0
