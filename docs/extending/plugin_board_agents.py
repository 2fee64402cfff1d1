"""A user's agents: a fixed hold action, and a "policy" trained elsewhere whose run
folder holds policy.json (one constant action per training seed)."""

import json
from pathlib import Path

import numpy as np

from agents.evaluation import ConstantAgent
from agents.registry import AgentSpec, register_agent


def hold(context):
    return ConstantAgent(np.full(10, 0.05, np.float32))


def policy(context):
    action = json.loads((Path(context.source) / "policy.json").read_text())["action"]
    return ConstantAgent(np.asarray(action, np.float32))


register_agent(AgentSpec("plugin-hold", "a fixed action", hold, "nothing", "tab:pink"))
register_agent(
    AgentSpec(
        "plugin-policy",
        "a run folder with policy.json",
        policy,
        "run folder",
        "tab:olive",
        run_file="policy.json",
        family="rl",
    )
)
