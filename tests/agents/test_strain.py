"""Strain observables, the target-to-strain fit and the strain-lift agent."""

from __future__ import annotations

import numpy as np
import pytest

from agents.koopman.edmd import KoopmanModel
from agents.koopman.lifting import DelayLift
from agents.koopman.strain import STRAIN_ROWS, log_so3, segment_strains, strain_outputs
from agents.mpc.agent import KoopmanMPCAgent
from agents.mpc.settings import MPCSettings
from agents.mpc.strain_agent import (
    STRAIN_DISTURBANCE_GAIN,
    StrainKoopmanMPCAgent,
    fit_target_action,
)
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import OBSERVATION_LAYOUT
from soft_shape_envs.statics import rotation_matrix, steady_tracking_frames


def _frames_along(tangent_rotation) -> np.ndarray:
    """Frames at s = 0, 0.2, ..., 1 for a rotation field R(s) (lab frame, columns d)."""
    return np.array([tangent_rotation(s) for s in np.linspace(0.0, 1.0, 6)])


def test_planar_arc_of_known_curvature():
    kappa = 2.5  # [1/m], bending about d2 (the y axis)
    frames = _frames_along(lambda s: rotation_matrix(np.array([0.0, kappa * s, 0.0])))
    strains = segment_strains(frames).reshape(5, 3)
    np.testing.assert_allclose(strains, [[0.0, kappa * 0.2, 0.0]] * 5, atol=1e-12)


def test_helix_has_constant_bending_and_twist_in_the_material_frame():
    # a rod frame rotating at constant material-frame rate (k1, k2, tau) is a helix
    rate = np.array([1.2, -0.7, 0.9])
    frames = _frames_along(lambda s: rotation_matrix(rate * s))
    strains = segment_strains(frames).reshape(5, 3)
    np.testing.assert_allclose(strains, np.tile(rate * 0.2, (5, 1)), atol=1e-12)


def test_log_map_inverts_rodrigues_up_to_large_angles():
    rng = np.random.default_rng(0)
    for angle in (1e-9, 1e-3, 0.5, 2.0, 3.0):
        axis = rng.normal(size=3)
        vector = angle * axis / np.linalg.norm(axis)
        np.testing.assert_allclose(log_so3(rotation_matrix(vector)), vector, atol=1e-9)


def test_target_fit_recovers_the_strains_of_a_physics_steady_state():
    config = RodConfig(n_elements=20)
    action = np.random.default_rng(1).uniform(-0.4, 0.4, 10)
    positions, orientations = steady_tracking_frames(config, action, 1000.0)
    fitted, residual = fit_target_action(config, positions[1:].ravel(), 1000.0)
    assert residual < 1e-4
    fit_positions, fit_orientations = steady_tracking_frames(config, fitted, 1000.0)
    np.testing.assert_allclose(
        segment_strains(fit_orientations), segment_strains(orientations), atol=2e-3
    )


def _strain_model(config: RodConfig) -> KoopmanModel:
    """A strain model fitted on synthetic steady-state data (contract tests only)."""
    rng = np.random.default_rng(0)
    outputs, inputs = [], []
    for _ in range(3):
        u = np.repeat(rng.uniform(-100, 100, (8, 10)), 10, axis=0)
        y = [strain_outputs(*steady_tracking_frames(config, u[0] / 1000.0, 1000.0))]
        for k in range(len(u)):
            target = strain_outputs(*steady_tracking_frames(config, u[k] / 1000.0, 1000.0))
            y.append(0.7 * y[-1] + 0.3 * target)
        outputs.append(np.array(y))
        inputs.append(u)
    model = KoopmanModel(DelayLift(n_outputs=33, n_inputs=10, delays=1))
    model.fit(
        list(zip(outputs, inputs, strict=True)),
        max_torque_density=1000.0,
        dataset_info={"rod_config": config.to_dict()},
    )
    model.metadata["lift"] = "strain"
    return model


def test_strain_agent_satisfies_the_predictor_contract(tmp_path):
    config = RodConfig(n_elements=10)
    model = _strain_model(config)
    path = tmp_path / "strain.npz"
    model.save(path)
    agent = KoopmanMPCAgent.load(path)
    assert isinstance(agent, StrainKoopmanMPCAgent)
    assert agent.disturbance_gain == STRAIN_DISTURBANCE_GAIN > 0  # offset-free by default
    assert KoopmanMPCAgent.load(path, disturbance_gain=0.0).disturbance_gain == 0.0
    positions, orientations = steady_tracking_frames(config, np.zeros(10), 1000.0)
    flat = OBSERVATION_LAYOUT.pack(
        positions, orientations, np.zeros((6, 3)), np.zeros((6, 3)), np.zeros(10)
    )
    goal = steady_tracking_frames(config, np.full(10, 0.05), 1000.0)[0][1:].ravel()
    single = {
        "observation": flat,
        "achieved_goal": positions[1:].ravel(),
        "desired_goal": goal.astype(np.float32),
    }
    action, state = agent.predict(single, state=None, episode_start=np.array([True]))
    assert action.shape == (10,) and action.dtype == np.float32 and state is None
    assert np.abs(action).max() <= 1.0 and np.abs(action).max() > 0
    batch = {key: np.stack([value, value]) for key, value in single.items()}
    actions, _ = agent.predict(batch, episode_start=np.array([True, True]))
    assert actions.shape == (2, 10)
    # env 0 is warm-started from the single call, env 1 is fresh: equal to OSQP's tolerance
    np.testing.assert_allclose(actions[0], actions[1], atol=1e-3)
    [fit] = agent.target_fits.values()
    assert fit["residual_m"] < 1e-4  # the reference is reachable


def test_strain_agent_rejects_a_position_model():
    model = KoopmanModel(DelayLift()).fit(
        [
            (
                np.random.default_rng(0).normal(size=(80, 18)),
                np.random.default_rng(1).normal(size=(79, 10)),
            )
        ],
        max_torque_density=1000.0,
    )
    with pytest.raises(ValueError, match=r"needs a model with \[.positions., .strains.\] outputs"):
        StrainKoopmanMPCAgent(model, MPCSettings())
    assert STRAIN_ROWS == tuple(range(18, 33))
