"""A policy distilled from an expert controller (Koopman-MPC) by DAgger.

The student is a small MLP from the env's observation and goal to the action,

    a = tanh(W_L h_{L-1} + b_L),  h_l = tanh(W_l h_{l-1} + b_l),  h_0 = (x - mu) / sigma,

with ``x = [observation (118,), desired_goal (3 n_tracked,)]`` and ``mu``, ``sigma`` the
training inputs' mean and standard deviation. Training is PyTorch (Adam on the mean
squared action error); inference is numpy (a few matrix products, no torch import), so
the student's control time is a small fraction of the MPC's.

:func:`distill` runs DAgger (Ross, Gordon & Bagnell, AISTATS 2011) with the expert's
actions as labels: iteration 0 rolls the expert out (behaviour cloning); each further
iteration rolls the current student out on new reset seeds while the expert, fed the
same observations, labels every visited state, and the student is retrained on all
labels so far. The expert is stateful (an MPC's estimator and delay history); it reads
the applied previous action from the observation, so it labels the student's states
as if it had been in control up to them. ``expert_samples`` counts the labels.

A student file is ``.npz`` (no pickle): the layers' weights ``W<l>`` ``(n_in, n_out)``
and biases ``b<l>``, ``input_mean``, ``input_std`` and ``metadata_json`` (format,
expert, samples, iterations, env arguments, wall-clock).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.evaluation import tell_task
from soft_shape_envs import ENV_ID
from soft_shape_envs.provenance import atomic_write_bytes

FloatArray = NDArray[np.float64]
STUDENT_FORMAT = "softarm-distilled-policy"
STUDENT_FORMAT_VERSION = 1


def policy_inputs(observation: Mapping[str, Any]) -> FloatArray:
    """The student's input ``[observation, desired_goal]``: ``(n_in,)`` or ``(n, n_in)``."""
    obs = np.asarray(observation["observation"], np.float64)
    goal = np.asarray(observation["desired_goal"], np.float64)
    return np.concatenate([obs, goal], axis=-1)


@dataclass(frozen=True)
class MLPPolicy:
    """The student network in numpy (see the module docstring).

    Attributes:
        weights: per layer ``(n_in, n_out)``; the last maps to the 10 actions.
        biases: per layer ``(n_out,)``.
        input_mean, input_std: ``(n_in,)`` standardisation of the inputs.
        metadata: JSON-ready provenance (expert, samples, iterations, ...).
    """

    weights: tuple[FloatArray, ...]
    biases: tuple[FloatArray, ...]
    input_mean: FloatArray
    input_std: FloatArray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __call__(self, inputs: FloatArray) -> FloatArray:
        """Actions in [-1, 1] for inputs ``(..., n_in)``."""
        h = (inputs - self.input_mean) / self.input_std
        for W, b in zip(self.weights, self.biases, strict=True):
            h = np.tanh(h @ W + b)
        return h

    def save(self, path: Path | str) -> None:
        """Write the ``.npz`` file atomically."""
        arrays: dict[str, Any] = {f"W{i}": W for i, W in enumerate(self.weights)}
        arrays |= {f"b{i}": b for i, b in enumerate(self.biases)}
        document = {"format": STUDENT_FORMAT, "format_version": STUDENT_FORMAT_VERSION}
        arrays |= {
            "input_mean": self.input_mean,
            "input_std": self.input_std,
            "metadata_json": np.array(json.dumps({**self.metadata, **document})),
        }
        atomic_write_bytes(Path(path), lambda handle: np.savez(handle, **arrays))

    @classmethod
    def load(cls, path: Path | str) -> MLPPolicy:
        """Read a student file (``ValueError`` naming the file if it is not one)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"distilled policy file not found: {path}")
        with np.load(path, allow_pickle=False) as data:
            files = set(data.files)
            metadata = json.loads(str(data["metadata_json"])) if "metadata_json" in files else {}
            if metadata.get("format") != STUDENT_FORMAT:
                raise ValueError(f"{path}: not a {STUDENT_FORMAT} file")
            if metadata.get("format_version") != STUDENT_FORMAT_VERSION:
                raise ValueError(
                    f"{path}: format_version {metadata.get('format_version')}, this package "
                    f"reads {STUDENT_FORMAT_VERSION}"
                )
            n_layers = sum(1 for name in files if name.startswith("W"))
            return cls(
                weights=tuple(data[f"W{i}"] for i in range(n_layers)),
                biases=tuple(data[f"b{i}"] for i in range(n_layers)),
                input_mean=data["input_mean"],
                input_std=data["input_std"],
                metadata=metadata,
            )


class DistilledAgent:
    """A :class:`MLPPolicy` as a Predictor (SB3's ``predict``; memoryless, so
    ``state`` passes through and ``deterministic`` changes nothing)."""

    def __init__(self, policy: MLPPolicy) -> None:
        self.policy = policy

    @classmethod
    def load(cls, path: Path | str) -> DistilledAgent:
        return cls(MLPPolicy.load(path))

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions ``(10,)`` or ``(n_envs, 10)`` float32 in [-1, 1]."""
        inputs = policy_inputs(observation)
        expected = self.policy.input_mean.shape[0]
        if inputs.shape[-1] != expected:
            raise ValueError(
                f"the policy takes {expected} inputs (observation + desired_goal), got "
                f"{inputs.shape[-1]}: was it distilled on a task with another goal size?"
            )
        return self.policy(inputs).astype(np.float32), state


@dataclass(frozen=True)
class DistillConfig:
    """DAgger's budget and the student's training.

    Attributes:
        episodes: episodes per iteration (one vector-env block of this many arms).
        iterations: DAgger iterations after the expert's own rollouts (0: plain
            behaviour cloning).
        hidden: hidden layer widths.
        epochs: passes over the aggregated labels after each iteration.
        batch_size: minibatch size.
        learning_rate: Adam's step size.
        seed: torch's seed and the first reset seed (iteration ``i`` resets arms
            ``seed + i * episodes, ...``).
    """

    episodes: int = 32
    iterations: int = 4
    hidden: tuple[int, ...] = (256, 256)
    epochs: int = 30
    batch_size: int = 256
    learning_rate: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("episodes", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(
                    f"DistillConfig.{name} must be at least 1, got {getattr(self, name)}"
                )
        if self.iterations < 0 or self.learning_rate <= 0 or not self.hidden:
            raise ValueError(
                "DistillConfig: iterations >= 0, learning_rate > 0 and at least one hidden "
                f"layer, got {self.iterations}, {self.learning_rate}, {self.hidden}"
            )


def _rollout(
    envs: gym.vector.VectorEnv,
    expert: Any,
    student: MLPPolicy | None,
    seed: int,
    n_steps: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One episode per arm from ``reset(seed=seed)``: the student acts (the expert if
    None) and the expert labels. Returns inputs ``(n, n_in)``, labels ``(n, 10)`` and
    the arms' final tracking errors ``(n_envs,)`` [m]."""
    obs, _ = envs.reset(seed=seed)
    starts = np.ones(envs.num_envs, dtype=bool)
    inputs, labels = [], []
    info: dict[str, Any] = {}
    for _ in range(n_steps):
        label, _ = expert.predict(obs, episode_start=starts, deterministic=True)
        x = policy_inputs(obs)
        inputs.append(x)
        labels.append(np.asarray(label, np.float64))
        action = label if student is None else student(x)
        obs, _, _, _, info = envs.step(np.asarray(action, np.float32))
        starts = np.zeros(envs.num_envs, dtype=bool)
    return np.concatenate(inputs), np.concatenate(labels), np.asarray(info["tracking_error_m"])


def _fit(inputs: FloatArray, labels: FloatArray, config: DistillConfig) -> MLPPolicy:
    """Train the student on all labels so far (PyTorch, Adam, mean squared error)."""
    import torch

    torch.manual_seed(config.seed)
    mean, std = inputs.mean(axis=0), inputs.std(axis=0) + 1e-6
    x = torch.as_tensor((inputs - mean) / std, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    sizes = [x.shape[1], *config.hidden, y.shape[1]]
    layers = [torch.nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    network = torch.nn.Sequential(*[m for layer in layers for m in (layer, torch.nn.Tanh())])
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    generator = torch.Generator().manual_seed(config.seed)
    for _ in range(config.epochs):
        for batch in torch.randperm(len(x), generator=generator).split(config.batch_size):
            optimizer.zero_grad()
            loss = torch.mean((network(x[batch]) - y[batch]) ** 2)
            loss.backward()
            optimizer.step()
    return MLPPolicy(
        weights=tuple(layer.weight.detach().double().numpy().T.copy() for layer in layers),
        biases=tuple(layer.bias.detach().double().numpy().copy() for layer in layers),
        input_mean=mean,
        input_std=std,
    )


def distill(
    expert: Any,
    config: DistillConfig = DistillConfig(),
    env_kwargs: Mapping[str, Any] | None = None,
    on_iteration: Callable[[int, dict[str, Any]], None] | None = None,
) -> MLPPolicy:
    """DAgger from ``expert`` (a Predictor that takes batched observations) on the env
    ``SoftArmShape-v0(**env_kwargs)`` (default: the goal task's training split).

    Args:
        expert: the expert Predictor (e.g. a Koopman-MPC agent).
        config: the budget and training (:class:`DistillConfig`).
        env_kwargs: env arguments (``target`` default ``"random"``, whose
            ``random_target_split`` defaults to ``"train"``).
        on_iteration: called after each iteration with its index and its record.

    Returns:
        The student; its ``metadata`` records the expert samples, the iterations'
        rollout errors and losses, and the wall-clock.
    """
    kwargs: dict[str, Any] = {"target": "random", **(env_kwargs or {})}
    if kwargs["target"] == "random":
        kwargs.setdefault("random_target_split", "train")
    single = gym.make(ENV_ID, **kwargs)
    tell_task(expert, single)
    assert single.spec is not None and single.spec.max_episode_steps is not None
    n_steps = int(single.spec.max_episode_steps)
    single.close()
    # one step longer than the episodes: the vector env resets an arm in the step that
    # ends its episode, and the rollouts stop before that
    envs = gym.make_vec(
        ENV_ID,
        num_envs=config.episodes,
        vectorization_mode="vector_entry_point",
        **{**kwargs, "max_episode_steps": n_steps + 1},
    )
    started = time.perf_counter()
    inputs: list[FloatArray] = []
    labels: list[FloatArray] = []
    records: list[dict[str, Any]] = []
    student: MLPPolicy | None = None
    try:
        for iteration in range(config.iterations + 1):
            seed = config.seed + iteration * config.episodes
            x, y, final = _rollout(envs, expert, student, seed, n_steps)
            inputs.append(x)
            labels.append(y)
            student = _fit(np.concatenate(inputs), np.concatenate(labels), config)
            record = {
                "iteration": iteration,
                "actor": "expert" if iteration == 0 else "student",
                "reset_seeds": [seed, seed + config.episodes - 1],
                "rollout_final_error_m_median": float(np.median(final)),
                "expert_samples": int(sum(len(v) for v in labels)),
                "wall_clock_s": time.perf_counter() - started,
            }
            records.append(record)
            if on_iteration is not None:
                on_iteration(iteration, record)
    finally:
        envs.close()
    assert student is not None
    metadata = {
        "expert_samples": records[-1]["expert_samples"],
        "iterations": records,
        "config": {**config.__dict__, "hidden": list(config.hidden)},
        "env_kwargs": kwargs,
        "wall_clock_s": records[-1]["wall_clock_s"],
    }
    return MLPPolicy(
        student.weights, student.biases, student.input_mean, student.input_std, metadata
    )
