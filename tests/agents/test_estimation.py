"""The Kalman filter on the lifted model (agents.mpc.estimation) and its use by the MPC."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.koopman.edmd import PROCESS_NOISE_KEY, KoopmanModel
from agents.koopman.lifting import DelayLift
from agents.koopman.online import RecursiveLeastSquares, RLSSettings
from agents.mpc.adaptive import AdaptiveStrainKoopmanMPCAgent
from agents.mpc.estimation import (
    LiftedKalmanFilter,
    disturbance_noise,
    measurement_covariance,
    process_noise_covariance,
)
from agents.mpc.settings import EstimatorSettings, MPCSettings
from agents.mpc.strain_agent import StrainKoopmanMPCAgent
from soft_shape_envs.dataset import DatasetError
from soft_shape_envs.layout import OBSERVATION_LAYOUT


def _system(rng: np.random.Generator, n: int = 4, p: int = 2) -> tuple[Any, ...]:
    """A stable random (A, C) with SPD process and measurement covariances."""
    A = rng.normal(size=(n, n))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    C = rng.normal(size=(p, n))
    L = rng.normal(size=(n, n)) * 0.1
    Q = L @ L.T + 1e-3 * np.eye(n)
    M = rng.normal(size=(p, p)) * 0.2
    R = M @ M.T + 1e-2 * np.eye(p)
    return A, C, Q, R


def test_the_gain_converges_to_the_riccati_solution_of_scipy() -> None:
    rng = np.random.default_rng(0)
    A, C, Q, R = _system(rng)
    kalman = LiftedKalmanFilter(C, Q, R)
    kalman.start(np.zeros(4), np.eye(4), None)
    B, u = np.zeros((4, 1)), np.zeros(1)
    for _ in range(300):
        kalman.step(rng.normal(size=2), A, B, u)
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)  # the a-priori covariance
    K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    np.testing.assert_allclose(kalman.gain_, K, rtol=1e-8, atol=1e-10)
    # and the posterior covariance is (I - K C) P
    np.testing.assert_allclose(kalman.covariance, (np.eye(4) - K @ C) @ P, rtol=1e-7, atol=1e-10)


def test_the_estimate_error_has_the_covariance_the_filter_reports() -> None:
    """On simulated data of the model itself, the empirical covariance of x - x_hat
    matches the filter's steady-state posterior covariance (and beats the measurement)."""
    rng = np.random.default_rng(1)
    A, C, Q, R = _system(rng, n=3, p=3)
    C = np.eye(3)  # so that the raw measurement is an estimate to compare with
    B = rng.normal(size=(3, 1))
    kalman = LiftedKalmanFilter(C, Q, R)
    x = np.zeros(3)
    kalman.start(x, 1e-9 * np.eye(3), None)
    chol_q, chol_r = np.linalg.cholesky(Q), np.linalg.cholesky(R)
    errors, raw = [], []
    for k in range(20000):
        u = np.array([np.sin(0.01 * k)])
        x = A @ x + B @ u + chol_q @ rng.normal(size=3)
        y = C @ x + chol_r @ rng.normal(size=3)
        estimate = kalman.step(y, A, B, u)
        if k >= 100:
            errors.append(x - estimate)
            raw.append(x - y)
    empirical = np.cov(np.array(errors).T)
    np.testing.assert_allclose(empirical, kalman.covariance, rtol=0.06, atol=2e-4)
    assert np.trace(empirical) < 0.8 * np.trace(np.cov(np.array(raw).T))


def test_the_disturbance_state_finds_a_constant_offset_of_the_dynamics() -> None:
    """The offset-free state: a constant d that moves z by E d each step, as the QP
    predicts with it, is estimated without bias."""
    rng = np.random.default_rng(2)
    A, _, Q, _ = _system(rng, n=3, p=3)
    C, R = np.eye(3), 1e-4 * np.eye(3)
    d_true = np.array([0.02, -0.01, 0.005])
    Q_d, P_d = disturbance_noise(0.05, R)
    kalman = LiftedKalmanFilter(C, 1e-6 * np.eye(3), R, Q_d)
    x = np.zeros(3)
    kalman.start(x, R, P_d)
    B, u = np.zeros((3, 1)), np.zeros(1)
    estimates = []
    for _ in range(3000):
        x = A @ x + d_true  # E = C^+ = I
        estimates.append(kalman.step(x + 1e-2 * rng.normal(size=3), A, B, u)[3:])
    np.testing.assert_allclose(np.mean(estimates[1000:], axis=0), d_true, atol=1e-3)
    with pytest.raises(ValueError, match="kalman_disturbance_gain"):
        disturbance_noise(1.0, R)


def test_the_fit_records_the_covariance_of_its_residuals(tmp_path: Path) -> None:
    """A linear plant with known process noise: the recorded covariance is the noise's
    (within sampling error), survives save/load and becomes Q on the regressed rows."""
    rng = np.random.default_rng(3)
    n_y, m = 3, 2
    F = np.diag([0.9, 0.8, 0.7])
    G = rng.normal(size=(n_y, m))
    L = np.array([[1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.0, -0.3, 0.5]]) * 1e-3
    trajectories = []
    for _ in range(4):
        U = rng.uniform(-1, 1, size=(2000, m))
        Y = np.zeros((2001, n_y))
        for k in range(2000):
            Y[k + 1] = F @ Y[k] + G @ U[k] + L @ rng.normal(size=n_y)
        trajectories.append((Y, U))
    model = KoopmanModel(DelayLift(n_outputs=n_y, n_inputs=m)).fit(trajectories)
    model.save(tmp_path / "m.npz")
    loaded = KoopmanModel.load(tmp_path / "m.npz")
    record = loaded.metadata[PROCESS_NOISE_KEY]
    assert record["rows"] == [0, 1, 2]
    np.testing.assert_allclose(record["covariance"], L @ L.T, rtol=0.1, atol=5e-8)
    Q = process_noise_covariance(loaded)
    assert Q.shape == (loaded.n_features,) * 2
    np.testing.assert_allclose(Q[:3, :3], record["covariance"])
    assert np.all(Q[3:] == 0) and np.all(Q[:, 3:] == 0)  # the shift rows are exact


def test_an_old_model_file_gets_its_process_noise_from_its_data_or_a_clear_error(
    small_arm_strain_model: KoopmanModel,
) -> None:
    old = KoopmanModel(small_arm_strain_model.observable)
    old.A_, old.B_, old.C_ = (
        small_arm_strain_model.A_,
        small_arm_strain_model.B_,
        small_arm_strain_model.C_,
    )
    old.metadata = {
        k: v for k, v in small_arm_strain_model.metadata.items() if k != PROCESS_NOISE_KEY
    }
    recomputed = process_noise_covariance(old)  # from the folders its metadata names
    np.testing.assert_allclose(
        recomputed, process_noise_covariance(small_arm_strain_model), rtol=1e-9, atol=1e-15
    )
    old.metadata.pop(PROCESS_NOISE_KEY)
    old.metadata["dataset"] = {**old.metadata["dataset"], "paths": ["/nonexistent/data"]}
    with pytest.raises(DatasetError, match="refit it with `softarm fit`"):
        process_noise_covariance(old)


def test_measurement_covariance_carries_the_sensor_model_to_the_outputs(
    small_arm_strain_model: KoopmanModel,
) -> None:
    """Positions get sigma^2 exactly; strains (from the frames) match a Monte Carlo of
    the env's own noise model."""
    from soft_shape_envs.perturbations import add_noise, noise_scales

    agent = StrainKoopmanMPCAgent(small_arm_strain_model)
    env = gym.make("SoftArmShape-v0", target="C", n_elements=20)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(np.full(10, 0.5, dtype=np.float32))
    env.close()
    clean = np.asarray(obs["observation"], dtype=np.float64)
    sigma = 0.005
    R = measurement_covariance(agent._outputs, clean, sigma, 1.0)
    positions = list(agent.outputs.rows("positions"))
    np.testing.assert_allclose(np.diag(R)[positions], sigma**2, rtol=1e-6)
    rng = np.random.default_rng(0)
    scales = noise_scales(sigma, 1.0)
    samples = np.array([add_noise(clean.astype(np.float32), scales, rng) for _ in range(4000)])
    empirical = np.cov(agent._outputs(samples.astype(np.float64)).T)
    strains = list(agent.outputs.rows("strains"))
    np.testing.assert_allclose(
        np.diag(R)[strains], np.diag(empirical)[strains], rtol=0.1, atol=1e-7
    )
    assert OBSERVATION_LAYOUT.size == clean.size


def test_estimator_settings_reject_what_cannot_work() -> None:
    with pytest.raises(ValueError, match="state_estimator must be one of"):
        EstimatorSettings(state_estimator="ukf")
    with pytest.raises(ValueError, match="observation_noise_std must be finite and >= 0"):
        MPCSettings(observation_noise_std=-1e-3)
    with pytest.raises(ValueError, match="process_noise_scale must be finite and > 0"):
        MPCSettings(process_noise_scale=0.0)
    with pytest.raises(ValueError, match="kalman_disturbance_gain must be in"):
        MPCSettings(kalman_disturbance_gain=1.0)
    with pytest.raises(ValueError, match="would both filter the measurement"):
        MPCSettings(observation_noise_std=1e-3, observation_filter_gain=0.5)
    # the exponential filter with the measured state, or a noise-free sensor, is fine
    MPCSettings(observation_noise_std=1e-3, observation_filter_gain=0.5, state_estimator="measured")
    assert not MPCSettings(observation_filter_gain=0.5).estimator.kalman
    assert MPCSettings(observation_noise_std=1e-3).estimator.kalman


def test_on_the_real_arm_the_kalman_filter_beats_the_raw_measurement_under_noise(
    small_arm_strain_model: KoopmanModel, episode_error: Callable[..., float]
) -> None:
    """The strain agent on a 20-element arm with 5 mm sensor noise, 2 s on S: told the
    noise, the filtered agent ended 0.54 cm off, the unfiltered one 3.41 cm (C: 0.97
    against 1.47, U: 1.35 against 2.51 on this small model). Told no noise, the Kalman
    agent is the unfiltered one exactly."""
    raw = StrainKoopmanMPCAgent(small_arm_strain_model, MPCSettings(state_estimator="measured"))
    kalman = StrainKoopmanMPCAgent(small_arm_strain_model, MPCSettings(observation_noise_std=5e-3))
    assert kalman.estimator is not None and raw.estimator is None
    agents = (("raw", raw), ("kf", kalman))
    errors = {name: episode_error(a, "S", 200, observation_noise_std=5e-3) for name, a in agents}
    assert errors["raw"] > 0.02
    assert errors["kf"] < 0.3 * errors["raw"]
    assert errors["kf"] < 0.01
    untold = StrainKoopmanMPCAgent(small_arm_strain_model)
    assert untold.estimator is None
    fresh_raw = StrainKoopmanMPCAgent(  # a fresh one: warm starts carry across episodes
        small_arm_strain_model, MPCSettings(state_estimator="measured")
    )
    assert episode_error(untold, "S", 50) == episode_error(fresh_raw, "S", 50)


def test_results_record_the_estimator_only_where_it_changes_the_agent() -> None:
    """Settings told no noise record as before the filter (published cells stay
    current); a told sensor noise is recorded, and read back."""
    untold = MPCSettings().to_flat()
    assert not {"state_estimator", "observation_noise_std"} & set(untold)
    told = MPCSettings(observation_noise_std=1e-3).to_flat()
    assert told["observation_noise_std"] == 1e-3
    assert MPCSettings.from_dict(told).estimator.observation_noise_std == 1e-3


def test_the_mpc_step_runs_on_one_blas_thread_and_gives_back_the_callers(
    small_arm_strain_model: KoopmanModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The filter's and QP's small products under load: threads only wait for cores
    (soft_shape_envs.blas); the caller's BLAS threads are restored after each step."""
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads() -> list[int]:
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    agent = StrainKoopmanMPCAgent(small_arm_strain_model, MPCSettings(observation_noise_std=1e-3))
    seen: list[list[int]] = []
    act = agent._act

    def spy(*args: Any) -> Any:
        seen.append(blas_threads())
        return act(*args)

    monkeypatch.setattr(agent, "_act", spy)
    env = gym.make("SoftArmShape-v0", target="C", n_elements=20, observation_noise_std=1e-3)
    agent.set_task(env.unwrapped.tracked_points)
    obs, _ = env.reset(seed=0)
    with threadpool_limits(limits=2, user_api="blas"):  # a caller's, whatever make test set
        before = blas_threads()
        for start in (True, False, False):
            action, _ = agent.predict(obs, episode_start=np.array([start]))
            obs, *_ = env.step(action)
        after = blas_threads()
    env.close()
    assert set(before) == {2}
    assert seen and all(threads == [1] * len(threads) for threads in seen)
    assert after == before


def test_the_covariance_bound_scales_the_trace_down_and_leaves_a_smaller_one() -> None:
    rls = RecursiveLeastSquares(np.zeros((2, 3)), np.ones(3), RLSSettings(prior_variance=1e4))
    rls.bound_trace(6.0)
    np.testing.assert_allclose(rls.covariance_, 2.0 * np.eye(3))
    rls.bound_trace(60.0)  # below the bound: unchanged
    np.testing.assert_allclose(rls.covariance_, 2.0 * np.eye(3))


def test_told_a_noisy_sensor_the_first_transition_does_not_override_the_model(
    small_arm_strain_model: KoopmanModel, episode_error: Callable[..., float]
) -> None:
    """With the prior P_0 = 1e4 I the first update fits one noisy transition almost
    exactly; bounded before the update by the noise-weighted trace, the adapted model
    stays near the identified one, and the letter holds better under 1 mm noise (this
    20-element model, 2 s on S: 0.22 cm bounded against 0.72 cm; the adapted [A B]
    0.0008 from the identified one against 0.0028, Frobenius). Told no noise, nothing
    changes."""
    errors, moved = {}, {}
    for bound in (True, False):
        agent = AdaptiveStrainKoopmanMPCAgent(
            small_arm_strain_model,
            MPCSettings(observation_noise_std=1e-3, adaptation_bound_prior_under_noise=bound),
        )
        errors[bound] = episode_error(agent, "S", 200, observation_noise_std=1e-3)
        online = agent._online[0]
        assert agent.settings.adaptation.max_trace is not None
        assert np.trace(online.rls.covariance_) <= agent.settings.adaptation.max_trace + 1e-9
        identified = np.concatenate([agent.model.A_, agent.model.B_], axis=1)
        adapted = np.concatenate([online.A, online.B], axis=1)
        moved[bound] = float(np.linalg.norm(adapted - identified))
    assert moved[True] < 0.5 * moved[False]
    assert errors[True] < 0.5 * errors[False]
    nominal = [
        episode_error(
            AdaptiveStrainKoopmanMPCAgent(
                small_arm_strain_model, MPCSettings(adaptation_bound_prior_under_noise=bound)
            ),
            "S",
            50,
        )
        for bound in (True, False)
    ]
    assert nominal[0] == nominal[1]
    # recorded only where it changes an agent: published noise-free cells stay current
    assert "adaptation_bound_prior_under_noise" not in MPCSettings().to_flat()
    told = MPCSettings(observation_noise_std=1e-3).to_flat()
    assert told["adaptation_bound_prior_under_noise"] is True
