"""The paper's tip target on strain models identified from independently seeded data.

The adaptive strain agent's settings were tuned on the published identification
dataset (seeds 3 and 4). This script evaluates a registered agent on the tip target for
``--seconds`` on each model file given (fitted by the docs' strain protocol, each
from its own seeds) and prints a Markdown table: when the tip first comes within 1 cm,
when it stays within 1 cm to the end, the final error and the largest error after the
first arrival. The models are made by, for identification seed ``s``::

    softarm collect --out data/s$s/piecewise_a600 --protocol piecewise --amplitude 600 \\
        --duration 10 --n-train 10 --n-val 2 --seed $((10*s+3)) --arms-per-worker 6
    softarm collect --out data/s$s/piecewise_a1000 --protocol piecewise --amplitude 1000 \\
        --duration 10 --n-train 10 --n-val 2 --seed $((10*s+4)) --arms-per-worker 6
    softarm fit data/s$s/piecewise_a600 data/s$s/piecewise_a1000 --lift strain \\
        --out models/strain_s$s.npz

(``s = 0`` uses seeds 3 and 4: the published model). Then::

    python examples/tip_hold_seeds.py models/strain_s*.npz > results/tip_hold_seeds.md

``--agent`` picks any registered MPC agent (``koopman-mpc-strain-fast`` plays the tip
limit's trajectory first), ``--feedforward limit.json`` wraps it in that trajectory
(:class:`agents.mpc.feedforward.FeedforwardAgent`, hand-over at ``--handover`` s), and
``--set KEY=VALUE`` (repeatable) overrides an MPC setting (a flat name of
:class:`agents.mpc.settings.MPCSettings`, e.g. ``--set input_rate_weight=1``) of an
agent built from the model file's lift.
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np

import soft_shape_envs
from agents.evaluation import run_episode
from agents.experiments.evaluate import parse_env_overrides
from agents.experiments.limit import arrival_times
from agents.experiments.statistics import interquartile_mean
from agents.mpc.agent import load_agent
from agents.mpc.feedforward import Feedforward, FeedforwardAgent
from agents.registry import make_agent
from soft_shape_envs.executors import make_executor, run_jobs
from soft_shape_envs.provenance import git_commit
from soft_shape_envs.tables import markdown_table

THRESHOLD_M = 0.01
ADAPTIVE_AGENTS = ("koopman-mpc-adaptive", "koopman-mpc-strain-adaptive")


def build_agent(args: argparse.Namespace, path: str, scale: float) -> Any:
    """The agent of ``args`` for the model file ``path`` (env action scale ``scale``)."""
    overrides = parse_env_overrides(args.set)
    if overrides:
        adaptive = args.agent in ADAPTIVE_AGENTS
        agent: Any = load_agent(path, adaptive=adaptive, max_torque_density=scale, **overrides)
    else:
        agent = make_agent(args.agent, path, scale)
    if args.feedforward:
        agent = FeedforwardAgent(agent, Feedforward.from_limit(args.feedforward, args.handover))
    return agent


def model_row(args: argparse.Namespace, path: str) -> tuple[list[str], float | None, float]:
    """One table row of ``path`` and its time to 1 cm (staying) [s] and final error [m]."""
    steps = round(args.seconds / 0.01)
    env = gym.make(soft_shape_envs.ENV_ID, target="tip", max_episode_steps=steps)
    agent = build_agent(args, path, float(env.unwrapped.max_torque_density))  # type: ignore[attr-defined]
    record = run_episode(agent, env, seed=0)
    env.close()
    errors = np.asarray(record.errors_m[1:])
    times = arrival_times(errors, 0.01, THRESHOLD_M, hold_steps=1)
    stays = record.time_to_1cm_s  # the evaluator's: from then on within 1 cm
    after = None if times.reach_s is None else errors[round(times.reach_s / 0.01) - 1 :].max()
    row = [
        path,
        "never" if times.reach_s is None else f"{times.reach_s:.2f} s",
        "never" if stays is None else f"{stays:.2f} s",
        f"{100 * errors[-1]:.2f} cm",
        "-" if after is None else f"{100 * after:.2f} cm",
    ]
    return row, stays, float(errors[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+", help="strain-lift model files")
    parser.add_argument("--agent", default="koopman-mpc-strain-adaptive")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--feedforward", help="a softarm limit result (limit.json) to play first")
    parser.add_argument(
        "--handover", type=float, help="hand-over time [s] (default: arrival + 0.5)"
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--jobs", type=int, default=1, help="models run in parallel")
    args = parser.parse_args()
    rows, stays, finals = [], [], []
    with make_executor("process", max_workers=args.jobs) as executor:
        results = run_jobs(model_row, [(args, path) for path in args.models], executor)
    for row, stay, final in results:
        rows.append(row)
        stays.append(np.inf if stay is None else stay)
        finals.append(final)
    iqm_stay = interquartile_mean(stays)
    rows.append(
        [
            "IQM",
            "",
            "never" if not np.isfinite(iqm_stay) else f"{iqm_stay:.2f} s",
            f"{100 * interquartile_mean(finals):.2f} cm",
            "",
        ]
    )
    headers = ("model", "first within 1 cm", "within 1 cm to the end", "final", "worst after first")
    options = " ".join(
        [f"--agent {args.agent}"]
        + ([f"--feedforward {args.feedforward}"] if args.feedforward else [])
        + ([f"--handover {args.handover:g}"] if args.handover is not None else [])
        + [f"--set {item}" for item in args.set]
    )
    print(f"# {args.agent} on the tip target [0.1, 0.2, 0.3] m, {args.seconds:g} s\n")
    print(f"Made by `python examples/tip_hold_seeds.py {options} MODELS` at {git_commit()}.\n")
    print(markdown_table(headers, rows, ["left", "right", "right", "right", "right"]))


if __name__ == "__main__":
    main()
