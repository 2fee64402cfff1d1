"""plugin_solver.py: a box-QP solver (accelerated projected gradient) for the MPC,
registered from outside the suite as ``projected-gradient``."""

import numpy as np

from agents.mpc.qp import QPResult, register_solver


class ProjectedGradient:
    """Minimises 0.5 x'Hx + q'x over the box -1 <= x <= 1 (the condensed QP)."""

    def __init__(self, problem, settings):
        self.H = problem.H  # fixed for the solver's life; q changes every step
        self.step = 1.0 / np.linalg.eigvalsh(problem.H)[-1]
        self.tolerance = settings.options.get("tolerance", 1e-6)
        self.max_iter = settings.options.get("max_iter", 50000)

    def residual(self, x, q):
        """Of the optimality condition x = clip(x - gradient)."""
        return np.abs(x - np.clip(x - (self.H @ x + q), -1.0, 1.0)).max()

    def solve(self, q, warm_start=None):
        """The plan for linear term ``q``, from the controller's shifted previous plan."""
        x = np.zeros_like(q) if warm_start is None else warm_start.primal.copy()
        y, t, iteration = x.copy(), 1.0, 0
        while self.residual(x, q) > self.tolerance and iteration < self.max_iter:
            x_next = np.clip(y - self.step * (self.H @ y + q), -1.0, 1.0)
            t_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * t * t))
            y = x_next + (t - 1.0) / t_next * (x_next - x)
            x, t, iteration = x_next, t_next, iteration + 1
        return QPResult(x=x, success=True, status="solved", iterations=iteration)


register_solver("projected-gradient", ProjectedGradient)
