"""The MPC's published behaviour: actions of small fitted models on the real arm are
the ones recorded at commit 27fbab2 (before lifts, solvers and settings were reworked).

The reference file holds, per case, the actions of a few closed-loop steps with the
default solver (OSQP), and the platform it was recorded on
(:func:`soft_shape_envs.blas.numeric_platform`). The adaptive cases run past several
re-condensings, so a lost warm start on a rebuild changes them. On the recording
platform the actions must be bitwise equal; on another, within 1e-4: the first
machine's recording (27fbab2, OpenBLAS Haswell kernels) and today's code on an
AVX-512 Xeon (SkylakeX kernels) differed by 0 in the paper-lift cases, 1.4e-6 in the
fixed strain case and 3.1e-5 in the adaptive one (its recursive least squares carries
the difference on), and the file was recorded again there, at 75d3a43's code.
Regenerate (only when a changed default or a new platform is the point) with
``SOFTARM_RECORD_MPC_REFERENCE=1 pytest tests/agents/test_mpc_regression.py``.
"""

from __future__ import annotations

import json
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
from soft_shape_envs.blas import numeric_platform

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
    platform = json.dumps(numeric_platform(), sort_keys=True)
    if os.environ.get("SOFTARM_RECORD_MPC_REFERENCE"):
        np.savez(REFERENCE, **recorded, platform=np.array(platform))
        pytest.skip(f"recorded {REFERENCE}")
    with np.load(REFERENCE) as reference:
        assert sorted(reference.files) == sorted([*CASES, "platform"])
        same_platform = str(reference["platform"]) == platform
        for name, actions in recorded.items():
            if same_platform:
                np.testing.assert_array_equal(actions, reference[name], err_msg=name)
            np.testing.assert_allclose(actions, reference[name], rtol=0, atol=1e-4, err_msg=name)
            assert np.abs(actions).max() > 0.05, name  # the loop did move the arm
