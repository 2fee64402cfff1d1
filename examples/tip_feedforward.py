"""Write the packaged tip feedforward of ``koopman-mpc-strain-fast``.

Either a ``softarm limit`` result (``--limit limit.json``: its optimised knots), or an
agent's closed-loop actions on the default arm (``--agent NAME --model PATH``: one knot
per control step, the actions the agent applied from ``reset(seed=0)``). The trajectory
is re-simulated on the default arm to record its arrival (first time within 1 cm) and
written with the hand-over time to ``--out``::

    python examples/tip_feedforward.py --agent koopman-mpc-strain-adaptive \\
        --model models/koopman_strain.npz --seconds 2.5 --handover 2.5 \\
        --out agents/mpc/data/tip_feedforward.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.experiments.limit import (
    LimitSettings,
    ShootingProblem,
    agent_actions,
    arrival_times,
    control_sequence,
)
from agents.mpc.feedforward import Feedforward
from soft_shape_envs.provenance import atomic_write_text, git_commit

PERIOD_S = 0.01


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", help="a softarm limit result (limit.json)")
    parser.add_argument("--agent", help="or record this registered agent's actions")
    parser.add_argument("--model", help="the agent's model file")
    parser.add_argument("--seconds", type=float, default=2.5, help="recorded length [s]")
    parser.add_argument("--handover", type=float, required=True, help="hand-over time [s]")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    if (args.limit is None) == (args.agent is None):
        parser.error("give one of --limit and --agent")
    steps = round(args.seconds / PERIOD_S)
    if args.limit:
        document = json.loads(Path(args.limit).read_text())
        knot_times = tuple(document["settings"]["knot_times_s"])
        knots = np.asarray(document["best_knots"])
        source = f"softarm limit result {args.limit}"
    else:
        knots = agent_actions(args.agent, args.model, "tip", steps, {})
        knot_times = tuple(np.round(np.arange(steps) * PERIOD_S, 6))
        source = f"closed-loop actions of {args.agent} on {args.model}"
    # re-simulate the actions (one knot per control step) on the default arm
    actions = control_sequence(knots, knot_times, steps, PERIOD_S)
    every_step = tuple(np.arange(steps) * PERIOD_S)
    replay = ShootingProblem(
        LimitSettings(horizon_s=args.seconds, population=4, knot_times_s=every_step)
    )
    try:
        errors = replay.rollout(actions.reshape(1, -1))[0]
        goal = replay.goal_m
    finally:
        replay.close()
    arrival = arrival_times(errors, PERIOD_S, 0.01, hold_steps=1).reach_s
    spline = Feedforward(knot_times, knots, np.asarray(goal), PERIOD_S, args.handover)
    document = spline.document(arrival, source=source, commit=git_commit())
    atomic_write_text(args.out, json.dumps(document))
    print(f"{source}: within 1 cm at {arrival} s, hand-over {args.handover:g} s -> {args.out}")


if __name__ == "__main__":
    main()
