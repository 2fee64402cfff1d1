from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from soft_shape_envs.actuation import SplineTorqueMap, spline_basis
from soft_shape_envs.arm_shape_v0 import DEFAULT_MAX_TORQUE_DENSITY
from soft_shape_envs.config import RodConfig
from soft_shape_envs.physics import ArmSimulator
from soft_shape_envs.shapes import LETTER_CURVES, curve_points
from soft_shape_envs.statics import steady_tracking_points
from soft_shape_envs.targets import PAPER_TIP_TARGET_M, letter_library, letter_target


def test_spline_is_zero_at_the_ends_and_interpolates_the_knots():
    basis = spline_basis(600, 1.0)
    centres = (np.arange(600) + 0.5) / 600
    assert np.abs(basis[0]).max() < 0.02 and np.abs(basis[-1]).max() < 0.02
    for j in range(5):
        knot = np.argmin(np.abs(centres - (j + 1) / 6))
        assert basis[knot, j] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("amplitude", [50.0, 400.0])
def test_closed_form_statics_match_the_simulator(amplitude):
    """The statics equal PyElastica's long-time state (small and large deflection)."""
    config = RodConfig(n_elements=10, damping_model="uniform")
    action = np.random.default_rng(0).uniform(-1, 1, 10)
    sim = ArmSimulator(config)
    SplineTorqueMap(10, 1.0, amplitude).element_torques(action, sim.element_torques[0])
    sim.advance(40_000)  # 4 s: uniform damping has settled
    simulated = sim.tracking()[0][0]
    predicted = steady_tracking_points(config, action, amplitude)
    assert np.linalg.norm(simulated[-1] - [0, 0, 1]) > 0.1
    np.testing.assert_allclose(predicted, simulated, atol=1e-6)


def test_paper_tip_target_is_reachable_within_the_default_bound():
    config = RodConfig(n_elements=50)
    target = np.array(PAPER_TIP_TARGET_M)

    def miss(action):
        return steady_tracking_points(config, action, DEFAULT_MAX_TORQUE_DENSITY)[-1] - target

    start = np.array([0.66, 0.25, 0.97, -0.73, -0.12, 0.93, -1.0, -0.79, -0.89, -0.62])
    result = least_squares(miss, start, bounds=(-1, 1))
    assert np.linalg.norm(result.fun) < 1e-3


@pytest.mark.parametrize("letter", ["C", "S", "U"])
def test_letters_are_physics_steady_states_within_the_bound(letter):
    library = letter_library()
    entry = library["letters"][letter]
    assert np.abs(entry["torque_densities_n_m_per_m"]).max() <= library["bound_n_m_per_m"]
    assert library["bound_n_m_per_m"] <= 0.6 * DEFAULT_MAX_TORQUE_DENSITY
    config = RodConfig.from_dict(library["rod_config"])
    target = letter_target(letter, config, DEFAULT_MAX_TORQUE_DENSITY)
    np.testing.assert_allclose(target.points_m, np.array(entry["tracking_points_m"])[1:], atol=1e-8)
    # the reference resembles the letter it was fitted to
    assert entry["mean_residual_tracking_points_m"] < 0.05
    curve = curve_points(LETTER_CURVES[letter], config)[config.tracking_nodes()]
    np.testing.assert_allclose(curve, entry["letter_curve_tracking_points_m"], atol=1e-8)
    # and is far from straight: these are large deflections
    assert np.linalg.norm(target.points_m[-1] - [0, 0, 1]) > 0.5
