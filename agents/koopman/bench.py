"""Timing of Koopman rollouts (the Koopman half of ``softarm bench koopman``)."""

from __future__ import annotations

import time

import numpy as np

from agents.koopman.edmd import KoopmanModel


def time_koopman_steps(
    model: KoopmanModel, n_steps: int, repeats: int, batch: int | None = None
) -> list[float]:
    """Wall times [s] of an ``n_steps`` open-loop rollout (``batch`` initial states at
    once if given), per repeat."""
    rng = np.random.default_rng(0)
    n_b = model.n_features
    shape = (n_steps, model.n_inputs) if batch is None else (batch, n_steps, model.n_inputs)
    inputs = rng.uniform(-40.0, 40.0, shape)
    z0 = np.zeros(n_b) if batch is None else np.zeros((batch, n_b))
    model.rollout(z0, inputs[..., :1, :])  # warm up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.rollout(z0, inputs)
        times.append(time.perf_counter() - start)
    return times
