"""Recursive least squares against batch least squares, a plant that changes, and the
safeguards under the low excitation of a held set point."""

from __future__ import annotations

import numpy as np
import pytest

from agents.koopman.online import RecursiveLeastSquares, RLSSettings


def test_rls_equals_regularised_batch_least_squares_without_forgetting():
    rng = np.random.default_rng(0)
    n_targets, n_regressors, n_samples = 4, 7, 300
    scales = np.array([0.3, 0.3, 1.0, 1.0, 400.0, 400.0, 1.0])  # m, m, -, -, N*m/m, ...
    x = rng.normal(size=(n_samples, n_regressors)) * scales
    true = rng.normal(size=(n_targets, n_regressors)) / scales
    targets = x @ true.T + 1e-3 * rng.normal(size=(n_samples, n_targets))
    theta0 = true + 0.1 * rng.normal(size=true.shape) / scales
    settings = RLSSettings(prior_variance=10.0)
    rls = RecursiveLeastSquares(theta0, scales, settings)
    for row, target in zip(x, targets, strict=True):
        assert rls.update(row, target)
    # the same problem in closed form, on the scaled regressors
    xs = x / scales
    prior_information = np.eye(n_regressors) / settings.prior_variance
    lhs = prior_information + xs.T @ xs
    rhs = (theta0 * scales) @ prior_information + targets.T @ xs
    expected = np.linalg.solve(lhs, rhs.T).T / scales
    np.testing.assert_allclose(rls.theta_, expected, rtol=0, atol=1e-8 * np.abs(expected).max())
    np.testing.assert_allclose(rls.covariance_, np.linalg.inv(lhs), atol=1e-10)
    assert rls.n_updates == n_samples
    np.testing.assert_allclose(rls.theta_, true, atol=0.01 / scales.min())


def test_forgetting_tracks_a_plant_whose_gain_changes_mid_run():
    rng = np.random.default_rng(1)
    scales = np.ones(2)
    estimates = {}
    for forgetting in (1.0, 0.97):
        rls = RecursiveLeastSquares(np.array([[1.0, 0.0]]), scales, RLSSettings(forgetting))
        for step in range(1000):
            gain = 1.0 if step < 500 else 2.0  # t = gain * x0 + 0.5 * x1
            x = np.array([rng.normal(), rng.normal()])
            target = np.array([gain * x[0] + 0.5 * x[1] + 1e-3 * rng.normal()])
            rls.update(x, target)
        estimates[forgetting] = rls.theta_[0]
    assert estimates[0.97] == pytest.approx([2.0, 0.5], abs=0.01)
    # without forgetting the first half still weighs: the estimate sits near the average
    assert 1.3 < estimates[1.0][0] < 1.7


def test_safeguards_bound_the_covariance_over_10000_steps_of_constant_input():
    scales = np.ones(3)
    x = np.array([1.0, 0.5, -0.2])  # a held set point: the same regressors every step
    theta = np.array([[0.9, 0.1, 0.3]])
    target = theta @ x
    rng = np.random.default_rng(2)
    noisy = [target + 1e-4 * rng.normal(size=1) for _ in range(10_000)]

    plain = RecursiveLeastSquares(theta, scales, RLSSettings(forgetting=0.99))
    bounded = RecursiveLeastSquares(theta, scales, RLSSettings(forgetting=0.99, max_trace=10.0))
    dead_zone = RecursiveLeastSquares(theta, scales, RLSSettings(forgetting=0.99, dead_zone=1e-3))
    traces = []
    for sample in noisy:
        for rls in (plain, bounded, dead_zone):
            rls.update(x, sample)
        traces.append(np.trace(bounded.covariance_))
    # plain forgetting winds up: P grows by 1/lambda per step along unexcited directions
    # (here until round-off even breaks its positive definiteness)
    assert not np.isfinite(plain.covariance_).all() or np.abs(plain.covariance_).max() > 1e20
    assert max(traces) <= 10.0 + 1e-9
    assert np.linalg.eigvalsh(bounded.covariance_).min() > -1e-9
    np.testing.assert_allclose(bounded.theta_ @ x, target, atol=1e-3)
    assert np.abs(bounded.theta_).max() < 10  # no blow-up of the estimate either
    # errors inside the dead-zone are not learnt from: nothing changes
    assert dead_zone.n_updates == 0 and dead_zone.n_skipped == 10_000
    np.testing.assert_array_equal(dead_zone.theta_, theta)
    np.testing.assert_array_equal(dead_zone.covariance_, np.eye(3))


def test_rls_rejects_bad_settings_and_shapes():
    with pytest.raises(ValueError, match="forgetting"):
        RLSSettings(forgetting=0.0)
    with pytest.raises(ValueError, match="max_trace"):
        RLSSettings(max_trace=-1.0)
    with pytest.raises(ValueError, match="scales"):
        RecursiveLeastSquares(np.zeros((2, 3)), np.ones(2))
