"""The hyperparameter files: what they resolve to, checked against SB3 itself."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.hyperparams import (
    TASKS,
    algo_kwargs,
    hyperparams_digest,
    load_hyperparams,
    normalize_kwargs,
    resolve_hyperparams,
)

RESOLVED_FILE = Path(__file__).parent / "data" / "resolved_hyperparams.json"
"""The SB3 and VecNormalize arguments every shipped file resolved to at 27fbab2 (before
the files became RL Zoo files), and the digest of the hyperparameters a run records
(``run.json``, leaderboard rows): written by the loader of that commit."""
SHIPPED = {"ppo": ("ppo", "ppo_native8"), "sac": ("sac",), "td3": ("td3",)}


def plain(value: Any) -> Any:
    """SB3 arguments as JSON: classes by name, action noise by its mean and sigma."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in sorted(value.items())}
    if isinstance(value, list | tuple):
        return [plain(item) for item in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if hasattr(value, "_mu") and hasattr(value, "_sigma"):
        return {
            "noise": type(value).__name__,
            "mean": np.asarray(value._mu).tolist(),
            "sigma": np.asarray(value._sigma).tolist(),
        }
    return value


def resolved(algo: str, name: str, task: str) -> dict[str, Any]:
    hyperparams = load_hyperparams(task, resolve_hyperparams(name), None, algo)
    return {
        "sb3": plain(algo_kwargs(algo, hyperparams, task == "random", n_actions=10)),
        "normalize": plain(normalize_kwargs(hyperparams)),
        "recorded_sha256": hyperparams_digest(hyperparams),  # run.json, leaderboard rows
    }


def all_resolved() -> dict[str, Any]:
    return {
        f"{name}/{task}": resolved(algo, name, task)
        for algo, names in SHIPPED.items()
        for name in names
        for task in TASKS
    }


def test_every_shipped_file_resolves_to_the_arguments_it_resolved_to_before() -> None:
    expected = json.loads(RESOLVED_FILE.read_text(encoding="utf-8"))
    actual = all_resolved()
    assert sorted(actual) == sorted(expected)
    for key in expected:
        assert actual[key] == expected[key], key


if __name__ == "__main__":  # regenerate (only when a changed default is the point)
    RESOLVED_FILE.write_text(json.dumps(all_resolved(), indent=1, sort_keys=True) + "\n")
