"""The strain agents under sensor noise over many noise draws, not the grid's one.

The robustness grid runs one episode per cell (reset seed 0), so a cell is one draw of
the sensor noise. This script runs each noisy cell over several draws and prints a
Markdown table of the final error [cm] (median, mean and worst over the draws) for:

- ``fixed``: ``koopman-mpc-strain`` told the noise (its Kalman filter);
- ``adaptive``: ``koopman-mpc-strain-adaptive`` at its defaults;
- ``adaptive, prior unbounded``: the same with ``adaptation_bound_prior_under_noise``
  off (before it: the first update used the prior ``P_0 = 1e4 I`` on a noisy transition).

Cells: the letters with 1 mm and 5 mm noise (reset seeds ``0 .. --draws - 1``: the
letters' start is fixed, so the seed only draws the noise) and the 20 held-out targets
with 1 mm noise (reset seeds 0-19: one episode per target, each its own draw), 3 s
each on the default 50-element arm. Every model given is one row group, e.g.::

    python examples/noise_seeds.py models/koopman_strain.npz strain_s7.npz --jobs 2
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

AGENTS: dict[str, dict[str, Any]] = {
    "fixed": {"adaptive": False},
    "adaptive": {"adaptive": True},
    "adaptive, prior unbounded": {"adaptive": True, "adaptation_bound_prior_under_noise": False},
}
"""The agents compared: ``load_agent`` keywords."""

STEPS = 300
"""Control steps of an episode (3 s), as the grid's."""


def cells(draws: int) -> list[tuple[str, float, list[int]]]:
    """``(task, noise std [m], reset seeds)`` of every cell (task ``heldout``: the
    random task's held-out split)."""
    from soft_shape_envs.targets import N_HELDOUT_TARGETS
    from soft_shape_envs.tasks import HELDOUT_TASK

    letters = [(task, noise, list(range(draws))) for noise in (1e-3, 5e-3) for task in "CSU"]
    return letters + [(HELDOUT_TASK, 1e-3, list(range(N_HELDOUT_TARGETS)))]


def final_errors_cm(
    model: str, agent_name: str, task: str, noise: float, seeds: list[int]
) -> list[float]:
    """Final errors [cm] of one agent on one cell, an episode per seed."""
    import gymnasium as gym

    import soft_shape_envs
    from agents.evaluation import run_episode
    from agents.experiments.result_files import board_env_kwargs
    from agents.mpc.agent import load_agent

    env = gym.make(
        soft_shape_envs.ENV_ID,
        max_episode_steps=STEPS,
        **board_env_kwargs(task, {"observation_noise_std": noise}),
    )
    try:
        errors = []
        for seed in seeds:  # a fresh agent each episode: no warm start carried over
            options = dict(AGENTS[agent_name])
            agent = load_agent(
                model,
                adaptive=options.pop("adaptive"),
                max_torque_density=1000.0,
                observation_noise_std=noise,
                **options,
            )
            errors.append(100.0 * run_episode(agent, env, seed).final_error_m)
        return errors
    finally:
        env.close()


def main() -> None:
    from soft_shape_envs.executors import make_executor, run_jobs
    from soft_shape_envs.tasks import HELDOUT_TASK

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", help="strain-lift model files")
    parser.add_argument("--draws", type=int, default=5, help="noise draws of a letter cell")
    parser.add_argument("--jobs", type=int, default=1, help="cells run in parallel")
    args = parser.parse_args()
    jobs = [
        (model, agent, task, noise, seeds)
        for model in args.models
        for task, noise, seeds in cells(args.draws)
        for agent in AGENTS
    ]
    with make_executor("process", max_workers=args.jobs) as executor:
        results = run_jobs(final_errors_cm, jobs, executor, progress=True, label="cells")
    print("| model | cell | agent | median | mean | worst |")
    print("|---|---|---|---:|---:|---:|")
    for (model, agent, task, noise, seeds), errors in zip(jobs, results, strict=True):
        cell = f"{f'held-out ({len(seeds)})' if task == HELDOUT_TASK else task}, {noise * 1e3:g} mm"
        values = np.asarray(errors)
        print(
            f"| {Path(model).stem} | {cell} x {len(seeds)} | {agent} | {np.median(values):.3f} "
            f"| {values.mean():.3f} | {values.max():.3f} |"
        )


if __name__ == "__main__":
    main()
