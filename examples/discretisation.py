"""How far the discretised arm is from the continuum: the letters at 25-200 elements.

Each shipped letter's constant action (``soft_shape_envs/data/letters.json``) is held on
rods of 25, 50, 100 and 200 elements until the arm is still (uniform damping, so it
settles in about 1.5 s; from 100 elements on at half the axial CFL limit of dt,
at which uniform damping diverges). The script
writes, per letter and element count, the tracking points' distance [m] from the
closed-form statics (:mod:`soft_shape_envs.statics`) on a fine rod (``--fine``
elements, the continuum's stand-in), for the simulated steady state and for the
closed-form statics at the same element count, and how far the two agree. The docs'
table is generated from the file::

    python examples/discretisation.py --out results/discretisation.json
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import soft_shape_envs
from soft_shape_envs.config import RodConfig
from soft_shape_envs.provenance import git_commit, package_versions, write_json
from soft_shape_envs.settings import DEFAULT_MAX_TORQUE_DENSITY
from soft_shape_envs.targets import letter_target
from soft_shape_envs.tasks import LETTERS

SHAPE_POINTS = slice(1, 6)  # tracking points 1..5 (0 is the clamped base)


def simulated_points(letter: str, config: RodConfig, seconds: float) -> tuple[np.ndarray, float]:
    """Tracking points 1..5 (5, 3) [m] after holding ``letter``'s action for ``seconds``,
    and how far they moved over the last 0.5 s [m]."""
    steps = round(seconds / config.control_period_s)
    env = gym.make(
        soft_shape_envs.ENV_ID, target=letter, max_episode_steps=steps, **config.to_dict()
    )
    env.reset(seed=0)
    action = env.unwrapped.target.action.astype(np.float32)  # type: ignore[attr-defined]
    history = []
    for _ in range(steps):
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            where = f"{config.n_elements} elements, dt {config.time_step_s}"
            raise RuntimeError(f"{letter} diverged at {where}")
        history.append(obs["observation"][:18].reshape(6, 3)[SHAPE_POINTS].astype(np.float64))
    env.close()
    drift = float(np.linalg.norm(history[-1] - history[-1 - round(0.5 / 0.01)], axis=1).max())
    return history[-1], drift


def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean Euclidean distance [m] between two (5, 3) point sets."""
    return float(np.linalg.norm(a - b, axis=1).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", default="25,50,100,200")
    parser.add_argument("--fine", type=int, default=1600, help="elements of the limit")
    parser.add_argument("--seconds", type=float, default=5.0, help="hold time [s]")
    parser.add_argument("--out", default="results/discretisation.json")
    args = parser.parse_args()
    counts = [int(n) for n in args.elements.split(",")]
    scale = DEFAULT_MAX_TORQUE_DENSITY
    fine = RodConfig(n_elements=args.fine, time_step_s=1e-4 * 100 / args.fine)
    rows = []
    for letter, n in tqdm([(letter, n) for letter in LETTERS for n in counts]):
        # half the axial CFL limit from 100 elements on: uniform damping diverges at it
        dt = min(1e-4, 5e-5 * 100 / n)
        config = RodConfig(n_elements=n, time_step_s=dt, damping_model="uniform")
        limit = letter_target(letter, fine, scale).points_m  # points 1..5
        statics = letter_target(letter, config, scale).points_m  # points 1..5
        simulated, drift = simulated_points(letter, config, args.seconds)
        rows.append(
            {
                "letter": letter,
                "n_elements": n,
                "time_step_s": dt,
                "statics_to_limit_m": mean_distance(statics, limit),
                "simulated_to_limit_m": mean_distance(simulated, limit),
                "simulated_to_statics_m": mean_distance(simulated, statics),
                "tip_statics_to_limit_m": float(np.linalg.norm(statics[-1] - limit[-1])),
                "drift_last_0p5s_m": drift,
            }
        )
    write_json(
        args.out,
        {
            "generated_by": "python examples/discretisation.py",
            "commit": git_commit(),
            "versions": package_versions(),
            "fine_n_elements": args.fine,
            "hold_s": args.seconds,
            "damping_model": "uniform",
            "rows": rows,
        },
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
