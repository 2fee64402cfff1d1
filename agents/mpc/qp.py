"""Condensed (dense) linear MPC for a Koopman model (Korda & Mezic 2018).

Units: the decision variable is the stacked *normalised* action
``V = [v_0, ..., v_{Nh-1}]`` ``(Nh * m,)`` with box bounds ``-1 <= V <= 1`` (the
env's action space). The model's physical input matrix B [per N*m/m] is scaled to
``B_v = B * max_torque_density``, so the lifted state z (which holds u_{k-1} in
N*m/m) and the model are unchanged. Predicted tracked outputs ``y_1 .. y_Nh``::

    Y = Psi z_0 + Theta V + Gamma d,   Psi = [S C A^i],   Theta[i, j] = S C A^{i-j} B_v  (j <= i)

with S selecting the tracked output rows (tip: 3, shape: 15). ``d`` (n_y,) is an
optional constant disturbance on the one-step output prediction (offset-free MPC):
the lifted state moves by ``E d`` each step, ``E = C^+`` (so ``C E = I``), and
``Gamma[i] = S C (I + A + ... + A^{i-1}) E``. The QP is::

    min_V  1/2 V^T H V + q^T V   s.t.  -1 <= V <= 1
    H = 2 (Theta^T W Theta + R I + R_d D^T D + R_n I (x) P_null)          (constant)
    q = F_z z_0 + F_r r + F_u v_last + F_d d                              (per step)

where W holds the per-step tracking weights, D the first differences (row 0: v_0 -
v_last), P_null the projector on input directions that do not move the tracked points
(see :class:`~agents.mpc.settings.MPCSettings`). H and F are divided by the mean of
diag(H) so solver tolerances see an O(1) problem; the minimiser is unchanged.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import NDArray

from agents.mpc.settings import OSQP_OPTIONS, CostSettings, MPCSettings, SolverSettings

FloatArray = NDArray[np.float64]


class CondensedMPC:
    """The constant QP data for one (model, cost, tracked outputs) triple.

    Args:
        A: ``(n_b, n_b)`` Koopman transition.
        B: ``(n_b, m)`` input matrix per physical unit [per N*m/m].
        C: ``(n_y, n_b)`` output map [m].
        tracked_outputs: rows of y that enter the cost (e.g. ``range(15, 18)``: tip).
        cost: horizon and weights (:class:`~agents.mpc.settings.CostSettings`, or the
            ``cost`` of an :class:`~agents.mpc.settings.MPCSettings`).
        max_torque_density: action scale [N*m/m].
    """

    def __init__(
        self,
        A: FloatArray,
        B: FloatArray,
        C: FloatArray,
        tracked_outputs: Sequence[int],
        cost: CostSettings | MPCSettings,
        max_torque_density: float,
    ) -> None:
        A, B, C = (np.asarray(x, dtype=np.float64) for x in (A, B, C))
        tracked = _checked_tracked_outputs(A, B, C, tracked_outputs)
        if not max_torque_density > 0:
            raise ValueError(f"max_torque_density must be > 0, got {max_torque_density}")
        self.cost_settings = cost.cost if isinstance(cost, MPCSettings) else cost
        self.max_torque_density = float(max_torque_density)
        self.tracked_outputs = tuple(int(i) for i in tracked)
        nh, nt, (nb, m) = self.cost_settings.horizon, tracked.size, B.shape
        self.horizon, self.n_inputs, self.n_states, self.n_tracked = nh, m, nb, nt
        self.n_variables = nh * m
        self.n_outputs = int(C.shape[0])

        b_v = B * self.max_torque_density
        markov, self.Psi, self.Theta = _prediction_matrices(A, b_v, C[tracked], nh)
        self.Gamma = _disturbance_matrix(A, C, C[tracked], nh)
        self.null_projector = _null_input_projector(markov)
        self._w = _tracking_weights(self.cost_settings, nh, nt)
        self._build_qp()

    def _build_qp(self) -> None:
        """H and F (scaled to unit mean Hessian diagonal), F_d, bounds, factor of H."""
        cost, m, nh, n = self.cost_settings, self.n_inputs, self.horizon, self.n_variables
        w = self._w
        diff = np.eye(n) - np.eye(n, k=-m)  # (D V)_i = v_i - v_{i-1}
        first = np.zeros((n, m))
        first[:m] = np.eye(m)  # D V - first @ v_last
        theta_w = self.Theta.T * w
        hessian = 2.0 * (
            theta_w @ self.Theta
            + cost.input_weight * np.eye(n)
            + cost.input_rate_weight * diff.T @ diff
            + cost.null_input_weight * np.kron(np.eye(nh), self.null_projector)
        )
        hessian = 0.5 * (hessian + hessian.T)
        stacked_identity = np.tile(np.eye(self.n_tracked), (nh, 1))
        f_z = 2.0 * theta_w @ self.Psi
        f_r = -2.0 * theta_w @ stacked_identity
        f_u = -2.0 * cost.input_rate_weight * diff.T @ first
        self.cost_scale = float(1.0 / np.mean(np.diag(hessian)))
        self.H = hessian * self.cost_scale
        self.F = np.concatenate([f_z, f_r, f_u], axis=1) * self.cost_scale
        self.F_d = 2.0 * theta_w @ self.Gamma * self.cost_scale
        self._cho = scipy.linalg.cho_factor(self.H)
        self.lower_bound = -np.ones(n)
        self.upper_bound = np.ones(n)

    def linear_term(
        self,
        z0: FloatArray,
        reference: FloatArray,
        v_last: FloatArray,
        disturbance: FloatArray | None = None,
    ) -> FloatArray:
        """Linear term q of the QP.

        Args:
            z0: ``(n_b,)`` lifted state.
            reference: ``(n_tracked,)`` target of the tracked outputs [m].
            v_last: ``(m,)`` last commanded normalised action.
            disturbance: ``(n_y,)`` constant one-step output disturbance d (None: 0).
        """
        x = np.concatenate([np.ravel(z0), np.ravel(reference), np.ravel(v_last)])
        if x.size != self.F.shape[1]:
            raise ValueError(
                f"expected z0 ({self.n_states},), reference ({self.n_tracked},), v_last "
                f"({self.n_inputs},); got {x.size} values in total"
            )
        q = self.F @ x
        if disturbance is not None:
            d = np.ravel(disturbance)
            if d.size != self.n_outputs:
                raise ValueError(f"disturbance must be ({self.n_outputs},), got {d.shape}")
            q = q + self.F_d @ d
        return q

    def unconstrained_solution(self, q: FloatArray) -> FloatArray:
        """Minimiser of the QP without bounds, ``-H^{-1} q`` ``(Nh * m,)``."""
        return scipy.linalg.cho_solve(self._cho, -np.asarray(q, dtype=np.float64))

    def objective(self, V: FloatArray, q: FloatArray) -> float:
        """Scaled QP objective ``1/2 V^T H V + q^T V`` (constant term dropped)."""
        return float(0.5 * V @ self.H @ V + q @ V)

    def predict_tracked(
        self, z0: FloatArray, V: FloatArray, disturbance: FloatArray | None = None
    ) -> FloatArray:
        """Predicted tracked outputs y_1 .. y_Nh: ``(Nh, n_tracked)`` [m]."""
        predicted = self.Psi @ np.ravel(z0) + self.Theta @ np.ravel(V)
        if disturbance is not None:
            predicted = predicted + self.Gamma @ np.ravel(disturbance)
        return predicted.reshape(self.horizon, self.n_tracked)

    def cost(
        self,
        z0: FloatArray,
        reference: FloatArray,
        v_last: FloatArray,
        V: FloatArray,
        disturbance: FloatArray | None = None,
    ) -> float:
        """The unscaled MPC cost of a plan (all terms, see the module docstring)."""
        s = self.cost_settings
        error = (self.predict_tracked(z0, V, disturbance) - np.ravel(reference)).ravel()
        plan = np.ravel(V).reshape(self.horizon, self.n_inputs)
        rates = np.diff(np.vstack([np.ravel(v_last), plan]), axis=0)
        null = plan @ self.null_projector
        return float(
            error @ (self._w * error)
            + s.input_weight * np.sum(plan**2)
            + s.input_rate_weight * np.sum(rates**2)
            + s.null_input_weight * np.sum(null**2)
        )


def _checked_tracked_outputs(
    A: FloatArray, B: FloatArray, C: FloatArray, tracked_outputs: Sequence[int]
) -> NDArray[np.int_]:
    """The tracked rows as an index array, after checking the shapes of A, B and C."""
    nb = B.shape[0]
    if A.shape != (nb, nb):
        raise ValueError(f"A matrix is the wrong shape: {A.shape}, expected {(nb, nb)}")
    if C.ndim != 2 or C.shape[1] != nb:
        raise ValueError(f"C matrix is the wrong shape: {C.shape}, expected (n_y, {nb})")
    tracked = np.asarray(tracked_outputs, dtype=int)
    if tracked.ndim != 1 or tracked.size == 0 or tracked.min() < 0 or tracked.max() >= C.shape[0]:
        raise ValueError(f"tracked_outputs must index rows of C (0..{C.shape[0] - 1})")
    return tracked


def _prediction_matrices(
    A: FloatArray, b_v: FloatArray, c_t: FloatArray, nh: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Markov parameters ``S C A^k B_v`` ``(Nh, n_t, m)``, Psi and Theta."""
    (nt, nb), m = c_t.shape, b_v.shape[1]
    # Markov parameters S C A^k B_v and S C A^{k+1}, k = 0..Nh-1
    markov = np.empty((nh, nt, m))
    psi = np.empty((nh, nt, nb))
    ca = c_t.copy()
    for k in range(nh):
        markov[k] = ca @ b_v
        ca = ca @ A
        psi[k] = ca
    theta = np.zeros((nh, nt, nh, m))
    for i in range(nh):
        for j in range(i + 1):
            theta[i, :, j, :] = markov[i - j]
    return markov, psi.reshape(nh * nt, nb), theta.reshape(nh * nt, nh * m)


def _disturbance_matrix(A: FloatArray, C: FloatArray, c_t: FloatArray, nh: int) -> FloatArray:
    """Gamma: effect of a constant one-step output disturbance, injected by E = C^+."""
    injection = np.linalg.pinv(C)
    gamma = np.empty((nh, c_t.shape[0], C.shape[0]))
    carried = np.zeros_like(injection)  # (I + A + ... + A^{k}) E
    power = injection.copy()  # A^k E
    for k in range(nh):
        carried += power
        gamma[k] = c_t @ carried
        power = A @ power
    return gamma.reshape(nh * c_t.shape[0], C.shape[0])


def _null_input_projector(markov: FloatArray) -> FloatArray:
    """Projector on the input directions with no effect on the tracked outputs at the
    horizon end (the response to a held unit input)."""
    gain = markov.sum(axis=0)
    _, sv, vt = np.linalg.svd(gain)
    rank = int(np.sum(sv > 1e-6 * max(sv[0], 1e-300))) if sv.size else 0
    null_basis = vt[rank:]
    projector: FloatArray = null_basis.T @ null_basis
    return projector


def _tracking_weights(cost: CostSettings, nh: int, nt: int) -> FloatArray:
    """Diagonal of W: the tracking weight per step and tracked output, terminal scaled."""
    step_weights = np.full(nh, cost.tracking_weight)
    step_weights[-1] *= cost.terminal_weight_factor
    weights: FloatArray = np.repeat(step_weights, nt)
    return weights


@dataclass(frozen=True)
class WarmStart:
    """Where a solve starts: a plan and, when known, the bound multipliers.

    Attributes:
        primal: ``(Nh * m,)`` plan V (normalised actions).
        dual: ``(Nh * m,)`` multipliers of the box bounds ``-1 <= V <= 1`` (OSQP's y,
            proxsuite's z), or None when the solver that made it has none.
    """

    primal: FloatArray
    dual: FloatArray | None = None

    def shifted(self, n_inputs: int) -> WarmStart:
        """Moved one step earlier, the last input repeated: the next step's start."""
        dual = None if self.dual is None else shifted_plan(self.dual, n_inputs)
        return WarmStart(shifted_plan(self.primal, n_inputs), dual)


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        x: ``(Nh * m,)`` plan, None when the solve failed.
        success: solved (or solved inaccurately) with a finite plan.
        status: the solver's status text.
        iterations: the solver's iteration count (-1: not reported).
        dual: ``(Nh * m,)`` box-bound multipliers, None when the solver has none.
    """

    x: FloatArray | None
    success: bool
    status: str
    iterations: int
    dual: FloatArray | None = None


class QPSolver(Protocol):
    """Solves ``min 1/2 V^T H V + q^T V, -1 <= V <= 1`` for a fixed H, one q at a time.

    The public solver interface. A solver is built as ``factory(problem, settings)``
    from a :class:`CondensedMPC` (``H``, bounds, ``n_inputs``) and its
    :class:`~agents.mpc.settings.SolverSettings` (``options`` in the solver's own
    names). The controller owns the warm start: each :meth:`solve` receives the start
    to use (the previous solution shifted one step, also across a rebuild of the QP
    from an adapted model) or None. Register it with :func:`register_solver`;
    ``MPCSettings(solver=NAME)`` or ``--mpc-solver NAME`` selects it.
    """

    def solve(self, q: FloatArray, warm_start: WarmStart | None = None) -> QPResult:
        """Minimise for the linear term ``q`` ``(Nh * m,)`` from ``warm_start``; never
        raise for a hard QP (report ``success=False``)."""
        ...


SolverFactory = Callable[[CondensedMPC, SolverSettings], QPSolver]


def shifted_plan(plan: FloatArray, n_inputs: int) -> FloatArray:
    """A plan moved one step earlier, its last input repeated: the next warm start."""
    return np.concatenate([plan[n_inputs:], plan[-n_inputs:]])


def _finite(x: Any) -> bool:
    return x is not None and bool(np.all(np.isfinite(x)))


class OSQPSolver:
    """OSQP set up once; per step only ``q`` is updated (options: OSQP's own names,
    over :data:`~agents.mpc.settings.OSQP_OPTIONS`)."""

    def __init__(self, problem: CondensedMPC, settings: SolverSettings) -> None:
        import osqp

        n = problem.n_variables
        self.problem = problem
        self.options = settings.resolved_options(OSQP_OPTIONS)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=sp.csc_matrix(np.triu(problem.H)),
            q=np.zeros(n),
            A=sp.identity(n, format="csc"),
            l=problem.lower_bound,
            u=problem.upper_bound,
            verbose=False,
            warm_starting=settings.warm_start,
            **self.options,
        )
        self._solved = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)

    def solve(self, q: FloatArray, warm_start: WarmStart | None = None) -> QPResult:
        """OSQP on the linear term ``q`` (the QP set up once), from ``warm_start``."""
        self.solver.update(q=q)
        if warm_start is not None:
            n = self.problem.n_variables
            dual = np.zeros(n) if warm_start.dual is None else warm_start.dual
            self.solver.warm_start(x=warm_start.primal, y=dual)
        result = self.solver.solve(raise_error=False)
        x = np.asarray(result.x, dtype=np.float64)
        success = result.info.status_val in self._solved and _finite(x)
        return QPResult(
            x=x if success else None,
            success=success,
            status=str(result.info.status),
            iterations=int(result.info.iter),
            dual=np.asarray(result.y, dtype=np.float64).copy() if success else None,
        )


PROXSUITE_OPTIONS: dict[str, Any] = {
    "eps_abs": 1e-3,
    "eps_rel": 0.0,
    "max_iter": 4000,
    "warm_start_with_previous_result": True,
}
"""The options the suite sets on proxsuite's dense ProxQP: its ``settings`` (the same
absolute tolerance as OSQP on the normalised cost, no relative one, proxsuite's
default, and the same iteration limit) and ``warm_start_with_previous_result``
(:class:`ProxsuiteSolver`)."""


class ProxsuiteSolver:
    """proxsuite's dense ProxQP, set up once with the box as ``-1 <= I V <= 1``.

    The bounds are dense inequalities, not proxsuite's box constraints, because its
    explicit warm start takes the multipliers of inequalities only. An explicit warm
    start (``InitialGuess.WARM_START``) refactorises the KKT system on every solve
    (1.5 ms per solve at Nh = 25, m = 10 on this machine, against 0.4 ms without); so with
    ``warm_start_with_previous_result`` (default) a solver that solved its previous QP
    starts from that result with its factorisation kept (proxsuite's
    ``WARM_START_WITH_PREVIOUS_RESULT``, unshifted), and the warm start it is handed
    is used on its first solve, i.e. after the adaptive agent rebuilds the QP, and
    after a failed solve. The other options are attributes of proxsuite's ``settings``.
    """

    def __init__(self, problem: CondensedMPC, settings: SolverSettings) -> None:
        import proxsuite

        n = problem.n_variables
        self._guess = proxsuite.proxqp.InitialGuess
        self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self.qp = proxsuite.proxqp.dense.QP(n, 0, n)
        options = settings.resolved_options(PROXSUITE_OPTIONS)
        self.reuse_previous_result = bool(options.pop("warm_start_with_previous_result"))
        for key, value in options.items():
            if not hasattr(self.qp.settings, key):
                raise ValueError(f"proxsuite has no setting {key!r} (solver options)")
            setattr(self.qp.settings, key, value)
        self.qp.settings.initial_guess = self._guess.NO_INITIAL_GUESS
        self.qp.init(
            problem.H, np.zeros(n), None, None, np.eye(n), problem.lower_bound, problem.upper_bound
        )
        self._n = n
        self._has_result = False

    def solve(self, q: FloatArray, warm_start: WarmStart | None = None) -> QPResult:
        """Dense ProxQP on the linear term ``q``, from ``warm_start`` or its previous result."""
        self.qp.update(g=np.asarray(q, dtype=np.float64))
        if warm_start is None:
            self.qp.settings.initial_guess = self._guess.NO_INITIAL_GUESS
            self.qp.solve()
        elif self._has_result and self.reuse_previous_result:
            self.qp.settings.initial_guess = self._guess.WARM_START_WITH_PREVIOUS_RESULT
            self.qp.solve()
        else:
            self.qp.settings.initial_guess = self._guess.WARM_START
            dual = np.zeros(self._n) if warm_start.dual is None else warm_start.dual
            self.qp.solve(warm_start.primal, np.zeros(0), dual)
        results = self.qp.results
        x = np.array(results.x, dtype=np.float64)
        success = results.info.status == self._solved and _finite(x)
        self._has_result = success
        return QPResult(
            x=x if success else None,
            success=success,
            status=str(results.info.status),
            iterations=int(results.info.iter),
            dual=np.array(results.z, dtype=np.float64) if success else None,
        )


class QpsolversSolver:
    """Any ``qpsolvers`` backend by name (re-builds the problem each step: slower).

    Options go to ``qpsolvers.solve_problem`` under the backend's own names; a warm
    start is passed as the initial guess (``initvals``).
    """

    def __init__(self, problem: CondensedMPC, settings: SolverSettings) -> None:
        import qpsolvers

        if settings.name not in qpsolvers.available_solvers:
            raise ValueError(
                f"solver {settings.name!r} is neither registered ({sorted(QP_SOLVERS)}) nor "
                f"an installed qpsolvers backend ({sorted(qpsolvers.available_solvers)})"
            )
        self._qpsolvers = qpsolvers
        self.problem = problem
        self.name = settings.name
        self.options = dict(settings.options)

    def solve(self, q: FloatArray, warm_start: WarmStart | None = None) -> QPResult:
        """The ``qpsolvers`` backend on the linear term ``q``, from ``warm_start``'s primal."""
        qp = self._qpsolvers.Problem(
            P=self.problem.H, q=q, lb=self.problem.lower_bound, ub=self.problem.upper_bound
        )
        initial = None if warm_start is None else warm_start.primal
        with warnings.catch_warnings():
            # sparse backends convert the dense H on every call: this path's known cost
            warnings.simplefilter("ignore", self._qpsolvers.warnings.SparseConversionWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            solution = self._qpsolvers.solve_problem(
                qp, solver=self.name, initvals=initial, **self.options
            )
        x = solution.x
        success = bool(solution.found) and _finite(x)
        return QPResult(
            x=np.asarray(x, dtype=np.float64) if success else None,
            success=success,
            status="solved" if success else "failed",
            iterations=-1,
        )


QP_SOLVERS: dict[str, SolverFactory] = {}
"""Registered solvers by ``SolverSettings.name``. Any other name is looked up among the
installed ``qpsolvers`` backends (:class:`QpsolversSolver`)."""


def register_solver(name: str, factory: SolverFactory) -> None:
    """Make ``MPCSettings(solver=name)`` (and ``--mpc-solver name``) build
    ``factory(problem, solver_settings)``; ``ValueError`` if the name is taken."""
    if name in QP_SOLVERS:
        raise ValueError(f"QP solver {name!r} is already registered")
    QP_SOLVERS[name] = factory


def solver_names() -> list[str]:
    """The registered solvers, then the installed ``qpsolvers`` backends not among them
    (what ``--mpc-solver`` accepts)."""
    names = list(QP_SOLVERS)
    try:
        import qpsolvers
    except ImportError:
        return names
    return names + sorted(set(qpsolvers.available_solvers) - set(names))


def check_solver_name(name: str) -> str:
    """``name`` if it selects a solver (:func:`solver_names`), else ``ValueError`` listing
    them; for a command to fail before its run, not at its first solve."""
    names = solver_names()
    if name not in names:
        raise ValueError(f"unknown QP solver {name!r}; registered or installed: {names}")
    return name


def make_solver(problem: CondensedMPC, settings: SolverSettings | MPCSettings) -> QPSolver:
    """The registered solver ``settings.name`` (OSQP by default), otherwise the
    ``qpsolvers`` backend of that name (``ValueError`` if it is not installed)."""
    if isinstance(settings, MPCSettings):
        settings = settings.solver
    factory = QP_SOLVERS.get(settings.name, QpsolversSolver)
    return factory(problem, settings)


register_solver("osqp", OSQPSolver)
register_solver("proxsuite", ProxsuiteSolver)


class MPCController:
    """One receding-horizon controller: QP per step, fallback on solver failure.

    It keeps the last solution and hands the solver its shifted copy as the warm start
    (``warm_start=True``), also after :meth:`rebuild`. On failure (status not solved,
    non-finite solution or an exception from the backend) the previous action is
    returned, ``n_failures`` is incremented and the warm start stays the last good one.
    """

    def __init__(self, problem: CondensedMPC, solver: QPSolver, warm_start: bool = True) -> None:
        self.problem = problem
        self.solver = solver
        self.warm_start = warm_start
        self.n_solves = 0
        self.n_failures = 0
        self.solve_times_s: list[float] = []
        self.last_status = ""
        self.last_plan: FloatArray | None = None
        self._last_solution: WarmStart | None = None

    def rebuild(self, problem: CondensedMPC, solver: QPSolver) -> None:
        """Switch to the QP of a changed model (same tracked outputs): the new solver
        starts from the last solution, and the statistics carry on."""
        self.problem = problem
        self.solver = solver

    def next_warm_start(self) -> WarmStart | None:
        """The start the next solve receives: the last solution shifted one step."""
        if not self.warm_start or self._last_solution is None:
            return None
        return self._last_solution.shifted(self.problem.n_inputs)

    def step(
        self,
        z0: FloatArray,
        reference: FloatArray,
        v_last: FloatArray,
        disturbance: FloatArray | None = None,
    ) -> FloatArray:
        """First action of the optimal plan ``(m,)`` in [-1, 1] (normalised units).

        Args:
            z0: ``(n_b,)`` current lifted state (inputs inside it in N*m/m).
            reference: ``(n_tracked,)`` target of the tracked outputs [m].
            v_last: ``(m,)`` last commanded normalised action (the rate-penalty anchor).
            disturbance: ``(n_y,)`` estimated one-step output disturbance (None: 0).
        """
        start = time.perf_counter()
        q = self.problem.linear_term(z0, reference, v_last, disturbance)
        try:
            result = self.solver.solve(q, self.next_warm_start())
        except Exception as error:  # a backend error must not crash the control loop
            result = QPResult(x=None, success=False, status=f"error: {error}", iterations=-1)
        self.solve_times_s.append(time.perf_counter() - start)
        self.n_solves += 1
        self.last_status = result.status
        m = self.problem.n_inputs
        if not result.success or result.x is None:
            self.n_failures += 1
            self.last_plan = None
            return np.clip(np.asarray(v_last, dtype=np.float64), -1.0, 1.0)
        self.last_plan = result.x
        self._last_solution = WarmStart(result.x.copy(), result.dual)
        return np.clip(result.x[:m], -1.0, 1.0)
