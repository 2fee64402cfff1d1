"""Condensed QP, settings, fallback, and the Koopman-MPC agent's predictor contract."""

from __future__ import annotations

import copy
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents import KoopmanModel, KoopmanMPCAgent, Predictor
from agents.mpc.agent import SHAPE_OUTPUTS, TIP_OUTPUTS
from agents.mpc.qp import (
    QP_SOLVERS,
    CondensedMPC,
    MPCController,
    OSQPSolver,
    ProxsuiteSolver,
    QPResult,
    QpsolversSolver,
    WarmStart,
    make_solver,
    register_solver,
    shifted_plan,
)
from agents.mpc.settings import AdaptationSettings, CostSettings, MPCSettings, SolverSettings

SCALE = 200.0  # conftest.MAX_TORQUE
TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polish": True, "max_iter": 200000}


def _problem(model: KoopmanModel, tracked: tuple[int, ...], **kwargs: Any) -> CondensedMPC:
    settings = MPCSettings(max_torque_density=SCALE, **kwargs)
    assert model.A_ is not None and model.B_ is not None and model.C_ is not None
    return CondensedMPC(model.A_, model.B_, model.C_, tracked, settings, SCALE)


def _solver(**kwargs: Any) -> SolverSettings:
    """The solver settings that ``MPCSettings(**kwargs)`` gives (flat names)."""
    return MPCSettings(**kwargs).solver


def _state(model: KoopmanModel, plant: Any) -> np.ndarray:
    return model.lift_initial(np.stack([plant.y_rest, plant.y_rest]), np.zeros(10))


# ----------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("horizon", 0),
        ("horizon", 2.5),
        ("tracking_weight", 0.0),
        ("input_weight", -1e-6),
        ("input_rate_weight", float("nan")),
        ("terminal_weight_factor", float("inf")),
        ("solver", ""),
        ("max_torque_density", 0.0),
        ("eps_abs", 0.0),
        ("max_iter", 0),
        ("check_termination", 0),
        ("polish", 1),
        ("disturbance_gain", -0.1),
        ("disturbance_gain", 1.5),
    ],
)
def test_bad_settings_raise_value_error_naming_the_field(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=field):
        MPCSettings(**{field: value})


def test_settings_overrides_reject_unknown_fields() -> None:
    assert MPCSettings().with_overrides(horizon=10).horizon == 10
    with pytest.raises(ValueError, match="horizn"):
        MPCSettings().with_overrides(horizn=10)


# ---------------------------------------------------------------------- condensed QP


def test_condensed_predictions_equal_model_rollout(arm_model: KoopmanModel, arm_plant: Any) -> None:
    problem = _problem(arm_model, SHAPE_OUTPUTS, horizon=8)
    rng = np.random.default_rng(0)
    z0 = _state(arm_model, arm_plant) + rng.normal(size=47) * 1e-2
    plan = rng.uniform(-1, 1, size=(8, 10))
    rollout = arm_model.rollout(z0, plan * SCALE)[1:, list(SHAPE_OUTPUTS)]
    np.testing.assert_allclose(problem.predict_tracked(z0, plan.ravel()), rollout, atol=1e-12)


def test_condensed_disturbance_term_equals_rollout_with_the_disturbance_injected(
    arm_model: KoopmanModel, arm_plant: Any
) -> None:
    problem = _problem(arm_model, SHAPE_OUTPUTS, horizon=8)
    A, B, C = arm_model.A_, arm_model.B_, arm_model.C_
    assert A is not None and B is not None and C is not None
    rng = np.random.default_rng(1)
    z = _state(arm_model, arm_plant) + rng.normal(size=47) * 1e-2
    z0, plan, d = z.copy(), rng.uniform(-1, 1, size=(8, 10)), rng.normal(size=18) * 1e-3
    expected = []
    for v in plan:  # y_{k+1} = C (A z_k + B u_k) + d, fed back through the delays
        z = A @ z + B @ (v * SCALE) + np.linalg.pinv(C) @ d
        expected.append(C[list(SHAPE_OUTPUTS)] @ z)
    np.testing.assert_allclose(problem.predict_tracked(z0, plan.ravel(), d), expected, atol=1e-12)
    # the QP's linear term is the gradient of the cost with the disturbance in it
    reference, v_last = rng.normal(size=15) * 0.1, rng.uniform(-1, 1, 10)
    q = problem.linear_term(z0, reference, v_last, d)
    gradient = np.array(
        [
            (
                problem.cost(z0, reference, v_last, np.eye(80)[j] * 1e-4, d)
                - problem.cost(z0, reference, v_last, -np.eye(80)[j] * 1e-4, d)
            )
            / 2e-4
            for j in range(80)
        ]
    )
    np.testing.assert_allclose(q / problem.cost_scale, gradient, rtol=1e-5, atol=1e-9)


def _least_squares_plan(
    model: KoopmanModel,
    z0: np.ndarray,
    reference: np.ndarray,
    v_last: np.ndarray,
    tracked: tuple[int, ...],
    settings: MPCSettings,
    null_projector: np.ndarray,
) -> np.ndarray:
    """The MPC cost written as one big least-squares problem, built from rollouts."""
    nh, m = settings.horizon, 10
    n = nh * m
    base = model.rollout(z0, np.zeros((nh, m)))[1:, list(tracked)].ravel()
    columns = []
    for j in range(n):
        plan = np.zeros(n)
        plan[j] = 1.0
        response = model.rollout(z0, plan.reshape(nh, m) * SCALE)[1:, list(tracked)].ravel()
        columns.append(response - base)
    theta = np.array(columns).T
    weights = np.full(nh, settings.tracking_weight)
    weights[-1] *= settings.terminal_weight_factor
    sqrt_w = np.sqrt(np.repeat(weights, len(tracked)))
    diff = np.eye(n) - np.eye(n, k=-m)
    anchor = np.zeros(n)
    anchor[:m] = v_last
    rows = [
        sqrt_w[:, None] * theta,
        np.sqrt(settings.input_weight) * np.eye(n),
        np.sqrt(settings.input_rate_weight) * diff,
        np.sqrt(settings.null_input_weight) * np.kron(np.eye(nh), null_projector),
    ]
    rhs = [
        sqrt_w * (np.tile(reference, nh) - base),
        np.zeros(n),
        np.sqrt(settings.input_rate_weight) * anchor,
        np.zeros(n),
    ]
    plan, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return plan


@pytest.mark.parametrize("tracked", [SHAPE_OUTPUTS, TIP_OUTPUTS])
def test_unconstrained_solution_equals_direct_least_squares(
    arm_model: KoopmanModel, arm_plant: Any, tracked: tuple[int, ...]
) -> None:
    settings = MPCSettings(
        horizon=6, max_torque_density=SCALE, terminal_weight_factor=3.0, null_input_weight=1e-3
    )
    problem = _problem(
        arm_model,
        tracked,
        **{
            k: getattr(settings, k)
            for k in ("horizon", "terminal_weight_factor", "null_input_weight")
        },
    )
    rng = np.random.default_rng(1)
    z0 = _state(arm_model, arm_plant)
    reference = arm_plant.y_rest[list(tracked)] + rng.normal(size=len(tracked)) * 1e-3
    v_last = rng.uniform(-0.1, 0.1, size=10)
    q = problem.linear_term(z0, reference, v_last)
    plan = problem.unconstrained_solution(q)
    expected = _least_squares_plan(
        arm_model, z0, reference, v_last, tracked, settings, problem.null_projector
    )
    np.testing.assert_allclose(plan, expected, atol=1e-7 * max(1.0, np.abs(expected).max()))
    # the tip task leaves 7 input directions without effect on the tip: regularised
    assert np.trace(problem.null_projector) == pytest.approx(10 - min(10, len(tracked)))


def test_osqp_equals_unconstrained_solution_when_bounds_inactive(
    arm_model: KoopmanModel, arm_plant: Any
) -> None:
    problem = _problem(arm_model, SHAPE_OUTPUTS, **TIGHT)
    z0 = _state(arm_model, arm_plant)
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)] + 2e-3
    q = problem.linear_term(z0, reference, np.zeros(10))
    unconstrained = problem.unconstrained_solution(q)
    assert 0.05 < np.abs(unconstrained).max() < 0.9  # informative and inside the box
    result = OSQPSolver(problem, _solver(**TIGHT)).solve(q)
    assert result.success and result.x is not None
    np.testing.assert_allclose(result.x, unconstrained, atol=1e-6)


def test_osqp_respects_active_bounds_and_beats_clipping(
    arm_model: KoopmanModel, arm_plant: Any
) -> None:
    problem = _problem(arm_model, SHAPE_OUTPUTS, **TIGHT)
    z0 = _state(arm_model, arm_plant)
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)] + np.tile([0.15, -0.1, 0.0], 5)
    q = problem.linear_term(z0, reference, np.zeros(10))
    unconstrained = problem.unconstrained_solution(q)
    assert np.abs(unconstrained).max() > 1.5  # bounds matter
    result = OSQPSolver(problem, _solver(**TIGHT)).solve(q)
    assert result.success and result.x is not None
    x = result.x
    assert np.all(np.abs(x) <= 1 + 1e-7)
    assert np.sum(np.abs(x) > 1 - 1e-6) >= 10  # some bounds are active
    # KKT: gradient vanishes on free variables and points outward on active ones
    gradient = problem.H @ x + q
    free = np.abs(x) < 1 - 1e-6
    assert np.abs(gradient[free]).max() < 1e-6 * np.abs(gradient).max()
    assert np.all(gradient[x > 1 - 1e-6] <= 1e-9) and np.all(gradient[x < -1 + 1e-6] >= -1e-9)
    clipped = np.clip(unconstrained, -1, 1)
    v_last = np.zeros(10)
    assert problem.cost(z0, reference, v_last, x) < 0.98 * problem.cost(
        z0, reference, v_last, clipped
    )
    # the scaled QP objective and the MPC cost differ by a constant and a positive factor
    delta_qp = problem.objective(clipped, q) - problem.objective(x, q)
    delta_cost = problem.cost(z0, reference, v_last, clipped) - problem.cost(
        z0, reference, v_last, x
    )
    assert delta_qp == pytest.approx(delta_cost * problem.cost_scale, rel=1e-6)


def test_qpsolvers_backend_matches_osqp(arm_model: KoopmanModel, arm_plant: Any) -> None:
    qpsolvers = pytest.importorskip("qpsolvers")
    if "osqp" not in qpsolvers.available_solvers:
        pytest.skip("qpsolvers has no osqp backend")
    problem = _problem(arm_model, TIP_OUTPUTS, horizon=10)
    z0 = _state(arm_model, arm_plant)
    q = problem.linear_term(z0, arm_plant.y_rest[15:] + [0.1, 0.0, -0.02], np.zeros(10))
    result = QpsolversSolver(problem, SolverSettings()).solve(q)
    direct = OSQPSolver(problem, SolverSettings()).solve(q)
    assert result.success and result.x is not None and direct.x is not None
    assert problem.objective(result.x, q) == pytest.approx(
        problem.objective(direct.x, q), rel=1e-3, abs=1e-6
    )
    with pytest.raises(ValueError, match="'no-such-solver' is neither registered"):
        make_solver(problem, MPCSettings(solver="no-such-solver"))


# ------------------------------------------------------------------------ fallback


class _FailingSolver:
    def __init__(self, error: bool) -> None:
        self.error = error

    def solve(self, q: np.ndarray, warm_start: WarmStart | None = None) -> QPResult:
        if self.error:
            raise RuntimeError("backend crashed")
        return QPResult(x=None, success=False, status="primal infeasible", iterations=3)


@pytest.mark.parametrize("error", [False, True])
def test_controller_falls_back_to_previous_input(
    arm_model: KoopmanModel, arm_plant: Any, error: bool
) -> None:
    problem = _problem(arm_model, TIP_OUTPUTS)
    controller = MPCController(problem, _FailingSolver(error))
    v_last = np.linspace(-0.5, 0.5, 10)
    z0 = _state(arm_model, arm_plant)
    action = controller.step(z0, arm_plant.y_rest[15:] + 0.05, v_last)
    np.testing.assert_array_equal(action, v_last)
    assert (controller.n_solves, controller.n_failures) == (1, 1)


def test_max_iter_one_counts_as_failure(arm_model: KoopmanModel, arm_plant: Any) -> None:
    problem = _problem(arm_model, TIP_OUTPUTS, max_iter=1, check_termination=1)
    controller = MPCController(
        problem, make_solver(problem, _solver(max_iter=1, check_termination=1))
    )
    v_last = np.full(10, 0.25)
    action = controller.step(_state(arm_model, arm_plant), arm_plant.y_rest[15:] + 0.1, v_last)
    np.testing.assert_array_equal(action, v_last)
    assert controller.n_failures == 1 and "max" in controller.last_status.lower()


def test_qpsolvers_backend_honours_max_iter(arm_model: KoopmanModel, arm_plant: Any) -> None:
    pytest.importorskip("qpsolvers")
    problem = _problem(arm_model, TIP_OUTPUTS, max_iter=1, check_termination=1)
    z0 = _state(arm_model, arm_plant)
    q = problem.linear_term(z0, arm_plant.y_rest[15:] + 0.1, np.zeros(10))
    assert not QpsolversSolver(problem, _solver(max_iter=1, check_termination=1)).solve(q).success
    relaxed = _problem(arm_model, TIP_OUTPUTS, max_iter=4000)
    assert QpsolversSolver(relaxed, _solver(max_iter=4000)).solve(q).success


def test_shifted_plan_drops_the_first_input_and_repeats_the_last() -> None:
    plan = np.arange(6.0)  # three steps of two inputs
    np.testing.assert_array_equal(shifted_plan(plan, 2), [2.0, 3.0, 4.0, 5.0, 4.0, 5.0])


class _UnconstrainedClipped:
    """A registered test solver: the unconstrained minimiser, clipped to the box."""

    def __init__(self, problem: CondensedMPC, settings: SolverSettings) -> None:
        self.problem = problem

    def solve(self, q: np.ndarray, warm_start: WarmStart | None = None) -> QPResult:
        x = np.clip(self.problem.unconstrained_solution(q), -1.0, 1.0)
        return QPResult(x=x, success=True, status="solved", iterations=0)


def test_a_registered_solver_is_selected_by_name(
    arm_model: KoopmanModel, arm_plant: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(QP_SOLVERS, "clipped-test", _UnconstrainedClipped)
    problem = _problem(arm_model, SHAPE_OUTPUTS, solver="clipped-test")
    solver = make_solver(problem, _solver(solver="clipped-test"))
    assert isinstance(solver, _UnconstrainedClipped)
    z0 = _state(arm_model, arm_plant)
    q = problem.linear_term(z0, arm_plant.y_rest[3:] + 0.001, np.zeros(10))
    np.testing.assert_allclose(
        solver.solve(q).x, np.clip(problem.unconstrained_solution(q), -1.0, 1.0)
    )
    with pytest.raises(ValueError, match="already registered"):
        register_solver("osqp", _UnconstrainedClipped)


# --------------------------------------------------------------------------- agent


def _agent(model: KoopmanModel, **overrides: Any) -> KoopmanMPCAgent:
    return KoopmanMPCAgent(model, MPCSettings(max_torque_density=SCALE).with_overrides(**overrides))


def test_agent_single_observation_contract(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    agent = _agent(arm_model)
    agent.set_task("tip")
    assert isinstance(agent, Predictor)
    obs = observation_factory(arm_plant.y_rest, np.zeros(10), arm_plant.y_rest[15:] + 0.2)
    sentinel = (np.zeros(3),)
    action, state = agent.predict(obs, state=sentinel, episode_start=np.array([True]))
    assert state is sentinel
    assert action.shape == (10,) and action.dtype == np.float32
    assert np.all(np.abs(action) <= 1.0) and np.abs(action).max() > 0.1
    action2, state2 = agent.predict(obs)
    assert state2 is None and action2.shape == (10,)
    assert agent.stats["n_solves"] == 2 and agent.stats["failures"] == 0
    assert agent.stats["solve_ms_median"] > 0 and len(agent.solve_times_s) == 2


def test_agent_batched_observations_one_controller_per_env(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    agent = _agent(arm_model)
    rng = np.random.default_rng(2)
    singles = [
        observation_factory(
            arm_plant.y_rest + rng.normal(size=18) * 1e-3 * (np.arange(18) >= 3),
            rng.uniform(-0.2, 0.2, 10),
            arm_plant.y_rest[3:] + rng.normal(size=15) * 0.02,
        )
        for _ in range(3)
    ]
    batch = {key: np.stack([o[key] for o in singles]) for key in singles[0]}
    actions, state = agent.predict(batch, episode_start=np.ones(3, dtype=bool))
    assert actions.shape == (3, 10) and actions.dtype == np.float32 and state is None
    assert np.all(np.abs(actions) <= 1.0)
    assert len(agent._controllers) == 3
    # env i of the batch gets the same action as a fresh agent on env i alone
    for i, single in enumerate(singles):
        alone, _ = _agent(arm_model).predict(single, episode_start=np.array([True]))
        np.testing.assert_allclose(actions[i], alone, atol=1e-5)


def test_episode_start_resets_the_delay_history(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    agent = _agent(arm_model)
    agent.set_task("tip")
    goal = arm_plant.y_rest[15:]
    first = arm_plant.y_rest + 0.01 * (np.arange(18) >= 3)
    agent.predict(observation_factory(first, np.zeros(10), goal))
    agent.predict(observation_factory(arm_plant.y_rest, np.full(10, 0.5), goal))
    history = agent._histories[0]
    np.testing.assert_allclose(history.outputs, np.stack([first, arm_plant.y_rest]), atol=1e-7)
    np.testing.assert_allclose(history.inputs, [np.full(10, 0.5 * SCALE)])
    agent.predict(
        observation_factory(first, np.full(10, 0.1), goal), episode_start=np.array([True])
    )
    np.testing.assert_allclose(agent._histories[0].outputs, np.stack([first, first]), atol=1e-7)
    np.testing.assert_allclose(agent._histories[0].inputs, [np.full(10, 0.1 * SCALE)], rtol=1e-6)


def test_agent_falls_back_and_counts_failures(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    agent = _agent(arm_model, max_iter=1, check_termination=1)
    agent.set_task("tip")
    previous = np.linspace(-0.3, 0.3, 10)
    obs = observation_factory(arm_plant.y_rest, previous, arm_plant.y_rest[15:] + 0.1)
    action, _ = agent.predict(obs)
    np.testing.assert_allclose(action, previous, atol=1e-7)
    assert agent.stats["failures"] == 1


def test_agent_needs_the_action_scale(arm_model: KoopmanModel, tmp_path: Path) -> None:
    arm_model.metadata["max_torque_density_n_m_per_m"] = None
    with pytest.raises(ValueError, match="max_torque_density"):
        KoopmanMPCAgent(arm_model)
    arm_model.metadata["max_torque_density_n_m_per_m"] = SCALE
    path = tmp_path / "koopman.npz"
    arm_model.save(path)
    agent = KoopmanMPCAgent.load(path, horizon=10)
    assert agent.max_torque_density == SCALE and agent.settings.horizon == 10
    with pytest.raises(ValueError, match="desired_goal"):
        agent.predict({"observation": np.zeros(118), "desired_goal": np.zeros(4)})
    with pytest.raises(TypeError, match="Dict observation"):
        agent.predict(np.zeros(118))  # type: ignore[arg-type]


@pytest.mark.parametrize("tracked", [TIP_OUTPUTS, SHAPE_OUTPUTS])
def test_closed_loop_on_linear_plant_reaches_reachable_target(
    arm_model: KoopmanModel,
    arm_plant: Any,
    observation_factory: Callable,
    tracked: tuple[int, ...],
) -> None:
    rng = np.random.default_rng(3)
    target_action = rng.uniform(-0.7, 0.7, 10)
    target = arm_plant.y_rest + arm_plant.B1 @ (target_action * SCALE) / 0.1  # steady state
    reference = target[list(tracked)]
    # the model is exact here: no need for the tip task's robustness regularisation
    agent = _agent(arm_model, tip_input_weight=1e-6)
    agent.set_task("tip" if tracked == TIP_OUTPUTS else (1, 2, 3, 4, 5))
    y_prev = y = arm_plant.y_rest.copy()
    u_prev = np.zeros(10)
    initial_error = np.abs(y[list(tracked)] - reference).max()
    for k in range(150):
        obs = observation_factory(y, u_prev / SCALE, reference)
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        u = action.astype(np.float64) * SCALE
        y_prev, y, u_prev = y, arm_plant.step(y, y_prev, u, u_prev), u
    final_error = np.abs(y[list(tracked)] - reference).max()
    assert initial_error > 0.02
    assert final_error < 1e-4  # float32 observations limit the attainable precision
    assert agent.stats["failures"] == 0


def test_offset_free_mpc_removes_the_offset_of_a_wrong_model_gain(
    arm_model: KoopmanModel,
    arm_plant: Any,
    observation_factory: Callable,
) -> None:
    """The model's input gain is 30 % low: plain MPC settles off target, offset-free
    MPC (the disturbance estimate) settles on it."""
    wrong = copy.deepcopy(arm_model)
    assert wrong.B_ is not None
    wrong.B_ = wrong.B_ * 0.7
    rng = np.random.default_rng(4)
    target_action = rng.uniform(-0.5, 0.5, 10)
    target = arm_plant.y_rest + arm_plant.B1 @ (target_action * SCALE) / 0.1
    reference = target[list(SHAPE_OUTPUTS)]

    def final_error(gain: float) -> float:
        agent = _agent(wrong, disturbance_gain=gain)
        assert agent.disturbance_gain == gain
        y_prev = y = arm_plant.y_rest.copy()
        u_prev = np.zeros(10)
        for k in range(300):
            obs = observation_factory(y, u_prev / SCALE, reference)
            action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
            u = action.astype(np.float64) * SCALE
            y_prev, y, u_prev = y, arm_plant.step(y, y_prev, u, u_prev), u
        return float(np.abs(y[list(SHAPE_OUTPUTS)] - reference).max())

    assert final_error(0.0) > 1e-3
    assert final_error(0.3) < 1e-4
    assert _agent(wrong).disturbance_gain == 0.0  # the paper's MPC by default


def test_agents_never_import_pyelastica() -> None:
    code = (
        "import sys, agents, agents.mpc.agent, agents.koopman.edmd; "
        "bad = [m for m in sys.modules if m.split('.')[0] == 'elastica']; "
        "assert not bad, bad"
    )
    root = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=root)


def test_observation_filter_is_a_first_order_estimator_restarted_each_episode(
    arm_model: KoopmanModel, arm_plant: Any, observation_factory: Callable
) -> None:
    from soft_shape_envs.layout import OBSERVATION_LAYOUT

    agent = _agent(arm_model, observation_filter_gain=0.25)
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)]
    rng = np.random.default_rng(0)
    sensed = OBSERVATION_LAYOUT.slices["previous_action"].start
    deviations = []
    for k in range(400):
        noisy = arm_plant.y_rest + rng.normal(0.0, 1e-3, 18)
        obs = observation_factory(noisy, np.zeros(10), reference)
        agent.predict(obs, episode_start=np.array([k == 0]))
        state = agent._filter_states[0]
        if k == 0:  # an episode starts from the observation itself
            np.testing.assert_allclose(state, obs["observation"][:sensed], rtol=0, atol=0)
        deviations.append(state[:18] - arm_plant.y_rest)
    # a first-order filter of gain g passes sqrt(g / (2 - g)) of white noise: 0.38
    ratio = np.std(deviations[50:]) / 1e-3
    assert ratio == pytest.approx(np.sqrt(0.25 / 1.75), rel=0.1)
    agent.predict(obs, episode_start=np.array([True]))
    np.testing.assert_array_equal(agent._filter_states[0], obs["observation"][:sensed])
    with pytest.raises(ValueError, match="observation_filter_gain"):
        MPCSettings(observation_filter_gain=0.0)


# --------------------------------------------------- settings by concern, solvers


PUBLISHED_CELL_SETTINGS = {
    # agent_settings of a koopman-mpc row in results/robustness/robustness.json (27fbab2)
    "action_delay_steps": 0, "adaptation_dead_zone": 0.0, "adaptation_forgetting": 0.99,
    "adaptation_max_trace": 10.0, "adaptation_prior_variance": 10000.0,
    "check_termination": 5, "disturbance_gain": 0.0, "eps_abs": 0.001, "eps_rel": 0.001,
    "horizon": 25, "input_rate_weight": 0.1, "input_weight": 1e-06,
    "max_action_delay_steps": 0, "max_iter": 4000, "max_torque_density": 1000.0,
    "null_input_weight": 1.0, "observation_filter_gain": 1.0, "polish": False,
    "recondense_every": 10, "solver": "osqp", "terminal_weight_factor": 1.0,
    "tip_input_weight": 0.0001, "tracking_weight": 1.0, "warm_start": True,
}  # fmt: skip


def test_flat_settings_build_the_sections_and_record_as_before() -> None:
    flat = MPCSettings(horizon=10, eps_abs=1e-4, polish=True, adaptation_forgetting=0.95)
    nested = MPCSettings(
        cost=CostSettings(horizon=10),
        solver=SolverSettings(options={"eps_abs": 1e-4, "polishing": True}),
        adaptation=AdaptationSettings(forgetting=0.95),
    )
    assert flat == nested
    assert (flat.horizon, flat.eps_abs, flat.polish, flat.max_iter) == (10, 1e-4, True, 4000)
    # another solver by name starts from its own options (OSQP's do not carry over)
    assert flat.with_overrides(solver="proxsuite").solver == SolverSettings(name="proxsuite")
    # robustness cells recorded the flat names: an agent at its defaults matches them
    resolved = MPCSettings(max_torque_density=1000.0).with_overrides(
        disturbance_gain=0.0, observation_filter_gain=1.0, max_action_delay_steps=0
    )
    assert resolved.to_flat() == PUBLISHED_CELL_SETTINGS
    assert MPCSettings.from_dict(PUBLISHED_CELL_SETTINGS).to_flat() == PUBLISHED_CELL_SETTINGS
    assert MPCSettings.from_dict(resolved.to_dict()) == resolved
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['horizn'\]"):
        MPCSettings(horizn=10)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="adaptation_forgetting must be in"):
        AdaptationSettings(forgetting=0.0)
    with pytest.raises(ValueError, match="polish must be a bool"):
        MPCSettings(polish=1)


def _bounded_problem(model: KoopmanModel, plant: Any) -> tuple[CondensedMPC, np.ndarray]:
    problem = _problem(model, SHAPE_OUTPUTS, **TIGHT)
    z0 = _state(model, plant)
    reference = plant.y_rest[list(SHAPE_OUTPUTS)] + np.tile([0.15, -0.1, 0.0], 5)
    return problem, problem.linear_term(z0, reference, np.zeros(10))


def test_proxsuite_solves_the_bounded_qp_like_osqp(arm_model: KoopmanModel, arm_plant: Any) -> None:
    pytest.importorskip("proxsuite")
    problem, q = _bounded_problem(arm_model, arm_plant)
    tight = SolverSettings(name="proxsuite", options={"eps_abs": 1e-10, "max_iter": 100000})
    solver = make_solver(problem, tight)
    assert isinstance(solver, ProxsuiteSolver)
    cold = solver.solve(q)
    reference = OSQPSolver(problem, _solver(**TIGHT)).solve(q)
    assert cold.success and cold.x is not None and reference.x is not None
    assert np.sum(np.abs(cold.x) > 1 - 1e-6) >= 10  # active bounds
    np.testing.assert_allclose(cold.x, reference.x, atol=1e-5)
    # from the exact solution (primal and bound multipliers) it needs no iteration
    exact = make_solver(problem, replace(tight, options={**tight.options, "max_iter": 1}))
    warm = exact.solve(q, WarmStart(cold.x, cold.dual))
    assert warm.success and warm.iterations <= 1
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-8)
    with pytest.raises(ValueError, match="proxsuite has no setting 'eps_abz'"):
        make_solver(problem, SolverSettings(name="proxsuite", options={"eps_abz": 1.0}))


class _RecordingSolver:
    """OSQP that records the warm start each solve receives."""

    def __init__(self, problem: CondensedMPC, settings: SolverSettings) -> None:
        self.inner = OSQPSolver(problem, settings)
        self.received: list[WarmStart | None] = []

    def solve(self, q: np.ndarray, warm_start: WarmStart | None = None) -> QPResult:
        self.received.append(warm_start)
        return self.inner.solve(q, warm_start)


def test_the_controller_hands_a_rebuilt_solver_the_last_solution(
    arm_model: KoopmanModel, arm_plant: Any
) -> None:
    problem, q = _bounded_problem(arm_model, arm_plant)
    first = _RecordingSolver(problem, SolverSettings())
    controller = MPCController(problem, first)
    z0 = _state(arm_model, arm_plant)
    reference = arm_plant.y_rest[list(SHAPE_OUTPUTS)] + 0.01
    controller.step(z0, reference, np.zeros(10))
    controller.step(z0, reference, np.zeros(10))
    assert first.received[0] is None
    assert first.received[1] is not None
    plan = controller.last_plan
    assert plan is not None
    second = _RecordingSolver(problem, SolverSettings())
    controller.rebuild(problem, second)
    controller.step(z0, reference, np.zeros(10))
    [start] = second.received
    assert start is not None and start.dual is not None
    np.testing.assert_array_equal(start.primal, shifted_plan(plan, 10))
    cold = MPCController(problem, _RecordingSolver(problem, SolverSettings()), warm_start=False)
    cold.step(z0, reference, np.zeros(10))
    cold.step(z0, reference, np.zeros(10))
    assert cold.solver.received == [None, None]  # type: ignore[attr-defined]


def test_bench_mpc_runs_every_solver_on_the_same_episodes(
    tmp_path: Path, small_arm_paper_model: KoopmanModel
) -> None:
    pytest.importorskip("proxsuite")
    from agents.experiments.bench import bench_mpc, format_mpc_table

    path = tmp_path / "paper.npz"
    small_arm_paper_model.save(path)
    document = bench_mpc(path, ("osqp", "proxsuite"), tasks=("C", "tip"), steps=5, n_elements=20)
    rows = document["rows"]
    assert [(r["task"], r["solver"]) for r in rows] == [
        ("C", "osqp"), ("C", "proxsuite"), ("tip", "osqp"), ("tip", "proxsuite"),
    ]  # fmt: skip
    assert all(r["failures"] == 0 and r["solve_ms_p95"] >= r["solve_ms_median"] > 0 for r in rows)
    assert rows[0]["ratio_to_first"] == 1.0
    # the same QPs to the solvers' tolerances: the same closed loop within 1 mm
    assert abs(rows[0]["final_error_m"] - rows[1]["final_error_m"]) < 1e-3
    assert "| C | proxsuite |" in format_mpc_table(document)
    with pytest.raises(ValueError, match="unknown QP solver 'nope'"):
        bench_mpc(path, ("osqp", "nope"), steps=1)


def test_mpc_solver_reaches_the_agents_that_evaluate_leaderboard_and_robustness_build(
    tmp_path: Path, arm_model: KoopmanModel, capsys: pytest.CaptureFixture[str]
) -> None:
    import gymnasium as gym

    from agents.cli import main
    from agents.experiments.robustness import AgentEntry, _build_agent
    from agents.registry import make_agent

    path = tmp_path / "m.npz"
    arm_model.save(path)
    agent = make_agent("koopman-mpc-adaptive", path, SCALE, mpc_solver="proxsuite")
    assert agent.settings.solver.name == "proxsuite"  # type: ignore[attr-defined]
    assert make_agent("koopman-mpc", path, SCALE).settings.solver.name == "osqp"  # type: ignore[attr-defined]
    env = gym.make("SoftArmShape-v0", n_elements=5, max_torque_density=SCALE)
    built = _build_agent(AgentEntry("koopman-mpc", str(path), mpc_solver="proxsuite"), "C", env)
    env.close()
    assert built.settings.solver.name == "proxsuite"
    board = ["leaderboard", "--out", str(tmp_path / "board"), "--tasks", "C"]
    assert main([*board, "--mpc-solver", "no-such-solver"]) == 2  # before any evaluation
    assert "unknown QP solver 'no-such-solver'" in capsys.readouterr().err
    assert not (tmp_path / "board").exists()
