"""Synthetic plants and observations for the agents tests, and one small identified
model of the real arm (session-scoped: its data collection runs PyElastica once), and
a user's plugin module of agents written outside the repository."""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from agents.identification import fit_model
from agents.koopman.edmd import KoopmanModel
from agents.registry import AGENTS
from soft_shape_envs.collect import CollectionProtocol, collect
from soft_shape_envs.config import RodConfig
from soft_shape_envs.layout import OBSERVATION_LAYOUT

FloatArray = NDArray[np.float64]
N_Y, N_U = 18, 10


@dataclass(frozen=True)
class DelayPlant:
    """``y_{k+1} = A1 y_k + A2 y_{k-1} + B1 u_k + B2 u_{k-1} + c``, at rest before k = 0."""

    A1: FloatArray
    A2: FloatArray
    B1: FloatArray
    B2: FloatArray
    c: FloatArray
    y_rest: FloatArray

    def simulate(self, inputs: FloatArray, y_init: FloatArray | None = None) -> FloatArray:
        """Outputs ``(T + 1, n_y)`` for inputs ``(T, m)``, starting from y_init at rest."""
        y = self.y_rest if y_init is None else y_init
        outputs = np.empty((inputs.shape[0] + 1, y.size))
        outputs[0] = y
        y_prev, u_prev = y, np.zeros(inputs.shape[1])
        for k, u in enumerate(inputs):
            y_next = self.A1 @ y + self.A2 @ y_prev + self.B1 @ u + self.B2 @ u_prev + self.c
            y_prev, y, u_prev = y, y_next, u
            outputs[k + 1] = y
        return outputs

    def step(
        self, y: FloatArray, y_prev: FloatArray, u: FloatArray, u_prev: FloatArray
    ) -> FloatArray:
        return self.A1 @ y + self.A2 @ y_prev + self.B1 @ u + self.B2 @ u_prev + self.c


def random_delay_plant(rng: np.random.Generator) -> DelayPlant:
    """A generic stable plant with output and input delays, exactly in the d = 1 lift."""
    A1 = rng.normal(size=(N_Y, N_Y)) * 0.35 / np.sqrt(N_Y)
    A2 = rng.normal(size=(N_Y, N_Y)) * 0.2 / np.sqrt(N_Y)
    B1 = rng.normal(size=(N_Y, N_U)) * 1e-3
    B2 = rng.normal(size=(N_Y, N_U)) * 5e-4
    c = rng.normal(size=N_Y) * 0.1
    y_rest = np.linalg.solve(np.eye(N_Y) - A1 - A2, c)
    return DelayPlant(A1, A2, B1, B2, c, y_rest)


def arm_like_plant(rng: np.random.Generator, max_torque_density: float) -> DelayPlant:
    """A damped second-order plant shaped like the arm: base fixed, straight rest shape.

    Steady state ``y = y_rest + G u`` with u in N*m/m; a unit action moves points by
    a few centimetres.
    """
    y_rest = np.zeros(N_Y)
    y_rest[2::3] = np.linspace(0.0, 1.0, 6)
    gain = rng.normal(size=(N_Y, N_U)) * 0.03 / max_torque_density
    gain[:3] = 0.0  # the clamped base never moves
    a, b = 0.1, 0.4  # poles 0.5 and 0.8 per control step
    eye = np.eye(N_Y)
    return DelayPlant(
        A1=(1 - a + b) * eye,
        A2=-b * eye,
        B1=a * gain,
        B2=np.zeros((N_Y, N_U)),
        c=a * y_rest,
        y_rest=y_rest,
    )


def piecewise_constant_inputs(
    rng: np.random.Generator, n_steps: int, hold: int, amplitude: float
) -> FloatArray:
    """Random inputs ``(n_steps, 10)`` re-drawn every ``hold`` steps in [-amplitude, amplitude]."""
    n_blocks = -(-n_steps // hold)
    return np.repeat(rng.uniform(-amplitude, amplitude, size=(n_blocks, N_U)), hold, axis=0)[
        :n_steps
    ]


def make_observation(
    y: FloatArray, previous_action: FloatArray, desired_goal: FloatArray
) -> dict[str, NDArray[np.float32]]:
    """An env-like Dict observation for tracking-point outputs ``y`` (18,) [m]."""
    positions = np.asarray(y).reshape(6, 3)
    flat = OBSERVATION_LAYOUT.pack(
        positions=positions,
        orientations=np.tile(np.eye(3), (6, 1, 1)),
        velocities=np.zeros((6, 3)),
        angular_velocities=np.zeros((6, 3)),
        previous_action=previous_action,
    )
    goal = np.asarray(desired_goal, dtype=np.float32)
    achieved = positions[5] if goal.size == 3 else positions[1:].ravel()
    return {
        "observation": flat,
        "achieved_goal": np.asarray(achieved, dtype=np.float32),
        "desired_goal": goal,
    }


MAX_TORQUE = 200.0


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def arm_plant() -> DelayPlant:
    return arm_like_plant(np.random.default_rng(7), MAX_TORQUE)


@pytest.fixture
def arm_model(arm_plant: DelayPlant) -> KoopmanModel:
    """Koopman model fitted to the arm-like plant (exact in the lift), inputs in N*m/m."""
    data_rng = np.random.default_rng(8)
    data = []
    for _ in range(4):
        inputs = piecewise_constant_inputs(data_rng, 300, 30, MAX_TORQUE)
        data.append((arm_plant.simulate(inputs), inputs))
    return KoopmanModel().fit(data, max_torque_density=MAX_TORQUE)


@pytest.fixture
def observation_factory() -> Callable[..., dict[str, NDArray[np.float32]]]:
    return make_observation


@pytest.fixture
def delay_plant(rng: np.random.Generator) -> DelayPlant:
    return random_delay_plant(rng)


@pytest.fixture
def input_factory() -> Callable[..., FloatArray]:
    return piecewise_constant_inputs


def final_error_m(agent: Any, target: str, steps: int, **env_kwargs: Any) -> float:
    """The tracking error [m] after one episode of ``steps`` control steps of ``agent``
    on a 20-element ``SoftArmShape-v0`` (reset seed 0; ``env_kwargs``: perturbations)."""
    import gymnasium as gym

    import soft_shape_envs  # noqa: F401  (registers the env)

    env = gym.make(
        "SoftArmShape-v0", target=target, n_elements=20, max_episode_steps=steps, **env_kwargs
    )
    obs, info = env.reset(seed=0)
    for k in range(steps):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        obs, _, _, _, info = env.step(action)
    env.close()
    return float(info["tracking_error_m"])


@pytest.fixture
def episode_error() -> Callable[..., float]:
    """:func:`final_error_m`: one episode of an agent on the 20-element arm."""
    return final_error_m


@pytest.fixture(scope="session")
def small_arm_datasets(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two tiny identification sets of a 20-element arm: piecewise-constant actions,
    4 x 5 s at 600 and 1000 N*m/m."""
    root = tmp_path_factory.mktemp("small_arm")
    dirs: list[Path] = []
    for amplitude, seed in ((600.0, 3), (1000.0, 4)):
        protocol = CollectionProtocol(
            kind="piecewise", amplitude_n_m_per_m=amplitude, duration_s=5.0, n_train=4, n_val=0
        )
        collect(root / f"a{amplitude:.0f}", RodConfig(n_elements=20), protocol, seed=seed)
        dirs.append(root / f"a{amplitude:.0f}")
    return dirs


@pytest.fixture(scope="session")
def small_arm_strain_model(small_arm_datasets: list[Path]) -> KoopmanModel:
    """A strain-lift model of the 20-element arm fitted on :func:`small_arm_datasets`."""
    model: KoopmanModel = fit_model(small_arm_datasets, "strain")
    return model


@pytest.fixture(scope="session")
def small_arm_paper_model(small_arm_datasets: list[Path]) -> KoopmanModel:
    """The paper's lift fitted on :func:`small_arm_datasets`."""
    model: KoopmanModel = fit_model(small_arm_datasets, "paper")
    return model


PLUGIN = Path(__file__).resolve().parents[2] / "docs" / "extending" / "plugin_board_agents.py"
"""The Extending page's agent tutorial (``docs/extending.md`` shows it): a user's module
of agents written outside the repository."""


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The plugin module on the path and its runs ``runs/plugin-policy/C/seed_<n>``
    (seed 0: the zero action, seed 1: 0.2 everywhere; seed 2 unfinished); the agent
    registry is restored afterwards."""
    shutil.copy(PLUGIN, tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for seed, value in ((0, 0.0), (1, 0.2)):
        run = tmp_path / "runs" / "plugin-policy" / "C" / f"seed_{seed}"
        run.mkdir(parents=True)
        (run / "policy.json").write_text(json.dumps({"action": [value] * 10}))
    (tmp_path / "runs" / "plugin-policy" / "C" / "seed_2").mkdir()  # still training
    before = dict(AGENTS)
    yield tmp_path
    AGENTS.clear()
    AGENTS.update(before)
    sys.modules.pop("plugin_board_agents", None)
