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
from typing import Protocol

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numpy.typing import NDArray

from agents.mpc.settings import MPCSettings

FloatArray = NDArray[np.float64]


class CondensedMPC:
    """The constant QP data for one (model, settings, tracked outputs) triple.

    Args:
        A: ``(n_b, n_b)`` Koopman transition.
        B: ``(n_b, m)`` input matrix per physical unit [per N*m/m].
        C: ``(n_y, n_b)`` output map [m].
        tracked_outputs: rows of y that enter the cost (e.g. ``range(15, 18)``: tip).
        settings: weights and horizon.
        max_torque_density: action scale [N*m/m].
    """

    def __init__(
        self,
        A: FloatArray,
        B: FloatArray,
        C: FloatArray,
        tracked_outputs: Sequence[int],
        settings: MPCSettings,
        max_torque_density: float,
    ) -> None:
        A, B, C = (np.asarray(x, dtype=np.float64) for x in (A, B, C))
        nb, m = B.shape
        if A.shape != (nb, nb):
            raise ValueError(f"A matrix is the wrong shape: {A.shape}, expected {(nb, nb)}")
        if C.ndim != 2 or C.shape[1] != nb:
            raise ValueError(f"C matrix is the wrong shape: {C.shape}, expected (n_y, {nb})")
        tracked = np.asarray(tracked_outputs, dtype=int)
        if (
            tracked.ndim != 1
            or tracked.size == 0
            or tracked.min() < 0
            or tracked.max() >= C.shape[0]
        ):
            raise ValueError(f"tracked_outputs must index rows of C (0..{C.shape[0] - 1})")
        if not max_torque_density > 0:
            raise ValueError(f"max_torque_density must be > 0, got {max_torque_density}")
        self.settings = settings
        self.max_torque_density = float(max_torque_density)
        self.tracked_outputs = tuple(int(i) for i in tracked)
        nh, nt = settings.horizon, tracked.size
        self.horizon, self.n_inputs, self.n_states, self.n_tracked = nh, m, nb, nt
        self.n_variables = nh * m

        b_v = B * self.max_torque_density
        c_t = C[tracked]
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
        self.Psi = psi.reshape(nh * nt, nb)
        self.Theta = theta.reshape(nh * nt, nh * m)
        # Gamma: effect of a constant one-step output disturbance, injected by E = C^+
        injection = np.linalg.pinv(C)
        gamma = np.empty((nh, nt, C.shape[0]))
        carried = np.zeros_like(injection)  # (I + A + ... + A^{k}) E
        power = injection.copy()  # A^k E
        for k in range(nh):
            carried += power
            gamma[k] = c_t @ carried
            power = A @ power
        self.Gamma = gamma.reshape(nh * nt, C.shape[0])
        self.n_outputs = int(C.shape[0])

        step_weights = np.full(nh, settings.tracking_weight)
        step_weights[-1] *= settings.terminal_weight_factor
        w = np.repeat(step_weights, nt)  # diagonal of W
        n = self.n_variables
        diff = np.eye(n) - np.eye(n, k=-m)  # (D V)_i = v_i - v_{i-1}
        first = np.zeros((n, m))
        first[:m] = np.eye(m)  # D V - first @ v_last

        # Input directions with no effect on the tracked points at the horizon end.
        gain = markov.sum(axis=0)  # response at step Nh to a held unit input
        _, sv, vt = np.linalg.svd(gain)
        rank = int(np.sum(sv > 1e-6 * max(sv[0], 1e-300))) if sv.size else 0
        null_basis = vt[rank:]
        self.null_projector = null_basis.T @ null_basis

        theta_w = self.Theta.T * w
        hessian = 2.0 * (
            theta_w @ self.Theta
            + settings.input_weight * np.eye(n)
            + settings.input_rate_weight * diff.T @ diff
            + settings.null_input_weight * np.kron(np.eye(nh), self.null_projector)
        )
        hessian = 0.5 * (hessian + hessian.T)
        stacked_identity = np.tile(np.eye(nt), (nh, 1))
        f_z = 2.0 * theta_w @ self.Psi
        f_r = -2.0 * theta_w @ stacked_identity
        f_u = -2.0 * settings.input_rate_weight * diff.T @ first
        self.cost_scale = float(1.0 / np.mean(np.diag(hessian)))
        self.H = hessian * self.cost_scale
        self.F = np.concatenate([f_z, f_r, f_u], axis=1) * self.cost_scale
        self.F_d = 2.0 * theta_w @ self.Gamma * self.cost_scale
        self._w = w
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
        s = self.settings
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


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve."""

    x: FloatArray | None
    success: bool
    status: str
    iterations: int


class QPSolver(Protocol):
    """Solves ``min 1/2 V^T H V + q^T V, -1 <= V <= 1`` for a fixed H, one q at a time.

    The public solver interface. A solver is built as ``factory(problem, settings)``
    from a :class:`CondensedMPC` (``H``, bounds, ``n_inputs``) and
    :class:`~agents.mpc.settings.MPCSettings`; it must honour ``eps_abs``, ``eps_rel``
    and ``max_iter`` where its method has them, and with ``warm_start`` start each
    solve from the previous solution shifted one step (``[v_1 .. v_{Nh-1}, v_{Nh-1}]``).
    Register it with :func:`register_solver`; ``MPCSettings(solver=NAME)`` selects it.
    """

    def solve(self, q: FloatArray) -> QPResult:
        """Minimise for the linear term ``q`` ``(Nh * m,)``; never raise for a hard QP."""
        ...


SolverFactory = Callable[[CondensedMPC, MPCSettings], QPSolver]


def shifted_plan(plan: FloatArray, n_inputs: int) -> FloatArray:
    """A plan moved one step earlier, its last input repeated: the next warm start."""
    return np.concatenate([plan[n_inputs:], plan[-n_inputs:]])


class OSQPSolver:
    """OSQP set up once; per step only ``q`` is updated, warm started by a shifted plan."""

    def __init__(self, problem: CondensedMPC, settings: MPCSettings) -> None:
        import osqp

        self._osqp_module = osqp
        self.problem = problem
        n = problem.n_variables
        self.m = problem.n_inputs
        self.warm_start = settings.warm_start
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=sp.csc_matrix(np.triu(problem.H)),
            q=np.zeros(n),
            A=sp.identity(n, format="csc"),
            l=problem.lower_bound,
            u=problem.upper_bound,
            verbose=False,
            eps_abs=settings.eps_abs,
            eps_rel=settings.eps_rel,
            max_iter=settings.max_iter,
            check_termination=settings.check_termination,
            polishing=settings.polish,
            warm_starting=settings.warm_start,
        )
        self._solved = osqp.SolverStatus.OSQP_SOLVED
        self._inaccurate = osqp.SolverStatus.OSQP_SOLVED_INACCURATE
        self._x: FloatArray | None = None
        self._y: FloatArray | None = None

    def solve(self, q: FloatArray) -> QPResult:
        self.solver.update(q=q)
        if self.warm_start and self._x is not None and self._y is not None:
            x = shifted_plan(self._x, self.m)
            y = shifted_plan(self._y, self.m)
            self.solver.warm_start(x=x, y=y)
        result = self.solver.solve(raise_error=False)
        status = result.info.status_val
        x = np.asarray(result.x, dtype=np.float64)
        success = status in (self._solved, self._inaccurate) and bool(np.all(np.isfinite(x)))
        if success:
            self._x = x.copy()
            self._y = np.asarray(result.y, dtype=np.float64).copy()
        return QPResult(
            x=x if success else None,
            success=success,
            status=str(result.info.status),
            iterations=int(result.info.iter),
        )


QPSOLVERS_OPTIONS: dict[str, dict[str, str]] = {
    "osqp": {"eps_abs": "eps_abs", "eps_rel": "eps_rel", "max_iter": "max_iter"},
    "proxqp": {"eps_abs": "eps_abs", "eps_rel": "eps_rel", "max_iter": "max_iter"},
    "piqp": {"eps_abs": "eps_abs", "eps_rel": "eps_rel", "max_iter": "max_iter"},
    "scs": {"eps_abs": "eps_abs", "eps_rel": "eps_rel", "max_iter": "max_iters"},
    "clarabel": {"eps_abs": "tol_gap_abs", "eps_rel": "tol_gap_rel", "max_iter": "max_iter"},
}
"""MPCSettings fields -> each ``qpsolvers`` backend's own option names. Backends not
listed (active-set and interior-point methods such as quadprog, daqp, cvxopt) solve to
their own exactness and take none of them."""


class QpsolversSolver:
    """Any ``qpsolvers`` backend by name (re-builds the problem each step: slower).

    Passes the settings' tolerances and iteration limit under the backend's own names
    (:data:`QPSOLVERS_OPTIONS`) and, with ``warm_start``, the previous plan shifted one
    step as the initial guess.
    """

    def __init__(self, problem: CondensedMPC, settings: MPCSettings) -> None:
        import qpsolvers

        if settings.solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"solver {settings.solver!r} is not installed; registered: "
                f"{sorted(QP_SOLVERS)}; qpsolvers backends available: "
                f"{sorted(qpsolvers.available_solvers)}"
            )
        self._qpsolvers = qpsolvers
        self.problem = problem
        self.name = settings.solver
        self.warm_start = settings.warm_start
        names = QPSOLVERS_OPTIONS.get(self.name, {})
        self.options = {names[field]: getattr(settings, field) for field in names}
        self._x: FloatArray | None = None

    def solve(self, q: FloatArray) -> QPResult:
        qp = self._qpsolvers.Problem(
            P=self.problem.H,
            q=q,
            lb=self.problem.lower_bound,
            ub=self.problem.upper_bound,
        )
        initial = None
        if self.warm_start and self._x is not None:
            initial = shifted_plan(self._x, self.problem.n_inputs)
        with warnings.catch_warnings():
            # sparse backends convert the dense H on every call: this path's known cost
            warnings.simplefilter("ignore", self._qpsolvers.warnings.SparseConversionWarning)
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            solution = self._qpsolvers.solve_problem(
                qp, solver=self.name, initvals=initial, **self.options
            )
        x = solution.x
        success = bool(solution.found) and x is not None and bool(np.all(np.isfinite(x)))
        if success:
            self._x = np.asarray(x, dtype=np.float64)
        return QPResult(
            x=self._x if success else None,
            success=success,
            status="solved" if success else "failed",
            iterations=-1,
        )


QP_SOLVERS: dict[str, SolverFactory] = {}
"""Registered solvers by ``MPCSettings.solver`` name. Any other name is looked up among
the installed ``qpsolvers`` backends (:class:`QpsolversSolver`)."""


def register_solver(name: str, factory: SolverFactory) -> None:
    """Make ``MPCSettings(solver=name)`` build ``factory(problem, settings)``."""
    if name in QP_SOLVERS:
        raise ValueError(f"QP solver {name!r} is already registered")
    QP_SOLVERS[name] = factory


def make_solver(problem: CondensedMPC, settings: MPCSettings) -> QPSolver:
    """The registered solver ``settings.solver`` (OSQP by default), otherwise the
    ``qpsolvers`` backend of that name (``ValueError`` if it is not installed)."""
    factory = QP_SOLVERS.get(settings.solver, QpsolversSolver)
    return factory(problem, settings)


register_solver("osqp", OSQPSolver)


class MPCController:
    """One receding-horizon controller: QP per step, fallback on solver failure.

    On failure (status not solved, non-finite solution or an exception from the
    backend) the previous action is returned and ``n_failures`` is incremented.
    """

    def __init__(self, problem: CondensedMPC, solver: QPSolver) -> None:
        self.problem = problem
        self.solver = solver
        self.n_solves = 0
        self.n_failures = 0
        self.solve_times_s: list[float] = []
        self.last_status = ""
        self.last_plan: FloatArray | None = None

    def rebuild(self, problem: CondensedMPC, solver: QPSolver) -> None:
        """Switch to the QP of a changed model (same tracked outputs): the new solver
        starts from the old one's last solution, and the statistics carry on."""
        previous = self.solver
        for name in ("_x", "_y"):
            if hasattr(previous, name) and hasattr(solver, name):
                setattr(solver, name, getattr(previous, name))
        self.problem = problem
        self.solver = solver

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
            result = self.solver.solve(q)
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
        return np.clip(result.x[:m], -1.0, 1.0)
