"""End to end on the real PyElastica arm at few elements: collect -> fit -> validate ->
Koopman-MPC closed loop, and the CLI on the same path."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs  # noqa: F401
from agents.evaluation import ConstantAgent, evaluate, summarise
from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifting import DelayLift
from agents.koopman.validation import validate
from agents.mpc.agent import KoopmanMPCAgent
from soft_shape_envs.collect import CollectionProtocol, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.dataset import load_split
from soft_shape_envs.statics import steady_tracking_points

ROD = RodConfig(n_elements=10, damping_model="uniform")
PROTOCOL = CollectionProtocol(
    kind="piecewise",
    amplitude_n_m_per_m=30.0,
    duration_s=3.0,
    n_train=4,
    n_val=1,
    hold_min_s=0.2,
    hold_max_s=0.5,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("data")
    collect(path, ROD, PROTOCOL, seed=0, executor=ThreadPoolExecutor(1))
    return path


@pytest.fixture(scope="module")
def model(dataset, tmp_path_factory):
    fitted = KoopmanModel(DelayLift(n_outputs=18, n_inputs=10, delays=1))
    fitted.fit(load_split(dataset, "train"))
    path = tmp_path_factory.mktemp("model") / "koopman.npz"
    fitted.save(path)
    return path


def test_fit_and_validate_on_real_trajectories(dataset, model):
    fitted = KoopmanModel.load(model)
    assert fitted.A_.shape == (47, 47) and fitted.B_.shape == (47, 10)
    report = validate(fitted, load_split(dataset, "val"))
    # open loop over 3 s of unseen piecewise inputs: millimetres, not centimetres
    assert report["max_mean_rmse_m"] < 5e-3
    assert len(report["point_rmse_mm"]) == 6 and report["point_rmse_mm"][0] < 1e-6


def test_koopman_mpc_closes_the_loop_on_the_real_arm(model):
    action = np.array([0.04, 0.0, 0.02, 0.0, 0.0, 0.0, 0.02, 0.04, 0.0, 0.0])
    target = steady_tracking_points(ROD, action, 1000.0)[1:]
    env = gym.make("SoftArmShape-v0", target=target, rod_config=ROD, max_episode_steps=100)
    agent = KoopmanMPCAgent.load(model, max_torque_density=1000.0)
    [mpc] = evaluate(agent, env, seeds=[0])
    [zero] = evaluate(ConstantAgent(np.zeros(10)), env, seeds=[0])
    assert zero.final_error_m > 0.02  # the target is centimetres away
    assert mpc.final_error_m < 0.1 * zero.final_error_m
    assert mpc.time_to_1cm_s is not None and mpc.time_to_1cm_s < 1.0
    assert summarise([mpc])["diverged"] == 0


def test_cli_collect_fit_validate_evaluate(tmp_path, capsys):
    from agents.cli import main

    data, model_path = tmp_path / "data", tmp_path / "m.npz"
    assert (
        main(
            [
                "collect",
                "--out",
                str(data),
                "--n-elements",
                "5",
                "--duration",
                "0.5",
                "--n-train",
                "3",
                "--n-val",
                "1",
                "--protocol",
                "piecewise",
            ]
        )
        == 0
    )
    assert main(["fit", str(data), "--out", str(model_path)]) == 0
    assert main(["validate", str(model_path), str(data), "--json", str(tmp_path / "v.json")]) == 0
    report = json.loads((tmp_path / "v.json").read_text())
    assert {"min_mean_rmse_m", "max_mean_rmse_m", "point_rmse_mm"} <= set(report)
    out = tmp_path / "e.json"
    assert (
        main(
            [
                "evaluate",
                "--agent",
                "koopman-mpc",
                "--model",
                str(model_path),
                "--target",
                "tip",
                "--tip-target",
                "0.05,0,0.95",
                "--n-elements",
                "5",
                "--max-steps",
                "5",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    result = json.loads(out.read_text())
    assert {"final_error_m", "time_to_1cm_s", "solve_ms_median", "solve_ms_p95"} <= set(result)
    assert main(["fit", str(tmp_path / "nowhere"), "--out", str(model_path)]) == 2
    assert "no manifest" in capsys.readouterr().err
