"""The MPC's published behaviour: actions of small fitted models on the real arm are
the ones recorded at commit 27fbab2 (before lifts, solvers and settings were reworked).

The reference file holds, per case, the actions of a few closed-loop steps with the
default solver (OSQP). The adaptive cases run past several re-condensings, so a lost
warm start on a rebuild changes them. Regenerate (only when a changed default is the
point) with ``SOFTARM_RECORD_MPC_REFERENCE=1 pytest tests/agents/test_mpc_regression.py``;
``SOFTARM_MPC_REFERENCE_BITWISE=1`` compares bitwise (on the machine that recorded it).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import soft_shape_envs  # noqa: F401  (registers the env)
from agents.koopman.edmd import KoopmanModel
from agents.mpc.adaptive import AdaptiveKoopmanMPCAgent, AdaptiveStrainKoopmanMPCAgent
from agents.mpc.agent import KoopmanMPCAgent
from agents.mpc.strain_agent import StrainKoopmanMPCAgent

REFERENCE = Path(__file__).parent / "data" / "mpc_reference_actions.npz"
CASES: dict[str, tuple[str, type[Any], str, int]] = {
    # name: (model lift, agent class, target, steps)
    "paper_C": ("paper", KoopmanMPCAgent, "C", 25),
    "paper_adaptive_S": ("paper", AdaptiveKoopmanMPCAgent, "S", 35),
    "strain_tip": ("strain", StrainKoopmanMPCAgent, "tip", 25),
    "strain_adaptive_tip": ("strain", AdaptiveStrainKoopmanMPCAgent, "tip", 45),
}


def _actions(agent: Any, target: str, steps: int) -> np.ndarray:
    env = gym.make("SoftArmShape-v0", target=target, n_elements=20, max_episode_steps=steps)
    agent.set_task(env.unwrapped.tracked_points)  # what agents.evaluation tells it
    obs, _ = env.reset(seed=0)
    actions = []
    for k in range(steps):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        actions.append(action)
        obs, *_ = env.step(action)
    env.close()
    return np.asarray(actions, dtype=np.float64)


def test_default_solver_actions_match_the_recorded_reference(
    small_arm_paper_model: KoopmanModel, small_arm_strain_model: KoopmanModel
) -> None:
    models = {"paper": small_arm_paper_model, "strain": small_arm_strain_model}
    recorded = {
        name: _actions(agent_class(models[lift]), target, steps)
        for name, (lift, agent_class, target, steps) in CASES.items()
    }
    if os.environ.get("SOFTARM_RECORD_MPC_REFERENCE"):
        np.savez(REFERENCE, **recorded)
        pytest.skip(f"recorded {REFERENCE}")
    with np.load(REFERENCE) as reference:
        assert sorted(reference.files) == sorted(CASES)
        for name, actions in recorded.items():
            # 1e-6 leaves room for another BLAS; on the machine that recorded it, bitwise
            if os.environ.get("SOFTARM_MPC_REFERENCE_BITWISE"):
                np.testing.assert_array_equal(actions, reference[name], err_msg=name)
            np.testing.assert_allclose(actions, reference[name], rtol=0, atol=1e-6, err_msg=name)
            assert np.abs(actions).max() > 0.05, name  # the loop did move the arm
