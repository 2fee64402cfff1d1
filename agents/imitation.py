"""A policy distilled from an expert controller (Koopman-MPC) by DAgger.

The student acts in increments: from the last applied action ``a_prev`` (in the
observation) it adds a state-dependent gain times the feedback features,

    a = clip(a_prev + s_a * (G(x) @ (z / s_z)), -1, 1),
    z = [g - p, v, w],   x = [observation (118,), g, g - p],

where ``g`` and ``p`` are the desired and achieved goals (the task's tracked points,
``3 n_tracked``), ``v`` and ``w`` the tracking points' velocities and angular
velocities from the observation, ``s_a`` ``(10,)`` and ``s_z`` ``(n_z,)`` the
training labels' and features' standard deviations, and ``G(x)`` ``(10, n_z)`` a small
MLP (tanh hidden layers, linear output) of the standardised inputs, reshaped. The
increment vanishes at rest on the target (``z = 0``) whatever the network's fit, so a
student that settles settles on its target: the learnt policy has integral action,
as the offset-free MPC it imitates has. A student that regressed the action itself
(format 1) ended 1.02 cm off on the held-out targets where its expert ends 0.06 cm
off; its regression error is the offset. Training is PyTorch (Adam with a one-cycle
step size on the mean squared increment error, in units of ``s_a``); inference is
numpy (a few matrix products, no torch import).

:func:`distill` runs DAgger (Ross, Gordon & Bagnell, AISTATS 2011) with the expert's
actions as labels: iteration 0 rolls the expert out (behaviour cloning); each further
iteration rolls the current student out on new reset seeds while the expert, fed the
same observations, labels every visited state, and the student is retrained on all
labels so far. The expert is stateful (an MPC's estimator and delay history); it reads
the applied previous action from the observation, so it labels the student's states
as if it had been in control up to them. ``expert_samples`` counts the labels.

A student file is ``.npz`` (no pickle), format 2: the layers' weights ``W<l>``
``(n_in, n_out)`` and biases ``b<l>`` (float32, as trained), ``input_mean``,
``input_std``, ``feature_scale`` (``s_z``), ``increment_scale`` (``s_a``) and
``metadata_json`` (format, expert, samples, iterations, env arguments, wall-clock).
The student computes in float32, as it was trained and as the env's observations are:
half the memory traffic of float64 in its matrix products, about half its control time.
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
from soft_shape_envs.layout import ACTION_DIM, OBSERVATION_LAYOUT
from soft_shape_envs.provenance import atomic_write_bytes

FloatArray = NDArray[np.float64]
Array32 = NDArray[np.float32]
STUDENT_FORMAT = "softarm-distilled-policy"
STUDENT_FORMAT_VERSION = 2
_SLICES = OBSERVATION_LAYOUT.slices


def _student_arrays(observation: Mapping[str, Any]) -> tuple[Array32, Array32, Array32]:
    """Of a Dict observation, float32: the network's inputs ``x = [observation,
    desired_goal, desired - achieved]`` ``(..., n_in)``, the feedback features ``z =
    [desired - achieved, velocities, angular velocities]`` ``(..., n_z)`` (all zero at
    rest on the target) and the previous action ``(..., 10)``."""
    obs = np.asarray(observation["observation"], np.float32)
    goal = np.asarray(observation["desired_goal"], np.float32)
    error = goal - np.asarray(observation["achieved_goal"], np.float32)
    inputs = np.concatenate([obs, goal, error], axis=-1)
    rates = (obs[..., _SLICES["velocities"]], obs[..., _SLICES["angular_velocities"]])
    features = np.concatenate([error, *rates], axis=-1)
    return inputs, features, obs[..., _SLICES["previous_action"]]


@dataclass(frozen=True)
class MLPPolicy:
    """The student in numpy (see the module docstring).

    Attributes:
        weights: per layer ``(n_in, n_out)``; the last maps to the ``10 x n_z`` gains.
        biases: per layer ``(n_out,)``.
        input_mean, input_std: ``(n_in,)`` standardisation of the inputs.
        feature_scale: ``(n_z,)`` the feedback features' scale ``s_z``.
        increment_scale: ``(10,)`` the action increments' scale ``s_a``.
        metadata: JSON-ready provenance (expert, samples, iterations, ...).
    """

    weights: tuple[Array32, ...]
    biases: tuple[Array32, ...]
    input_mean: Array32
    input_std: Array32
    feature_scale: Array32
    increment_scale: Array32
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("input_mean", "input_std", "feature_scale", "increment_scale"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), np.float32))
        for name in ("weights", "biases"):
            arrays = tuple(np.asarray(a, np.float32) for a in getattr(self, name))
            object.__setattr__(self, name, arrays)

    @property
    def n_features(self) -> int:
        """``n_z``, the number of feedback features."""
        return int(self.feature_scale.shape[0])

    def gains(self, inputs: Array32) -> Array32:
        """``G(x)``: ``(..., 10, n_z)`` for inputs ``(..., n_in)``."""
        h = (np.asarray(inputs, np.float32) - self.input_mean) / self.input_std
        last = len(self.weights) - 1
        for i, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ W + b
            if i < last:
                h = np.tanh(h)
        return h.reshape(*h.shape[:-1], ACTION_DIM, self.n_features)

    def increment(self, inputs: Array32, features: Array32) -> Array32:
        """``s_a * (G(x) @ (z / s_z))``: ``(..., 10)``."""
        scaled = (np.asarray(features, np.float32) / self.feature_scale)[..., None]
        return (self.gains(inputs) @ scaled)[..., 0] * self.increment_scale

    def __call__(self, observation: Mapping[str, Any]) -> Array32:
        """Actions in [-1, 1] for a Dict observation, single ``(10,)`` or batched."""
        inputs, features, previous = _student_arrays(observation)
        return np.clip(previous + self.increment(inputs, features), -1.0, 1.0)

    def save(self, path: Path | str) -> None:
        """Write the ``.npz`` file atomically (weights as float32, the trained values)."""
        arrays: dict[str, Any] = {f"W{i}": W for i, W in enumerate(self.weights)}
        arrays |= {f"b{i}": b for i, b in enumerate(self.biases)}
        document = {"format": STUDENT_FORMAT, "format_version": STUDENT_FORMAT_VERSION}
        arrays |= {
            "input_mean": self.input_mean,
            "input_std": self.input_std,
            "feature_scale": self.feature_scale,
            "increment_scale": self.increment_scale,
            "metadata_json": np.array(json.dumps({**self.metadata, **document})),
        }
        atomic_write_bytes(Path(path), lambda handle: np.savez(handle, **arrays))

    @classmethod
    def load(cls, path: Path | str) -> MLPPolicy:
        """Read a student file (``ValueError`` naming the file if it is not one, or one of
        another format version)."""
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
                    f"reads {STUDENT_FORMAT_VERSION} (format 1 regressed the action itself; "
                    "distil it again with softarm distill)"
                )
            n_layers = sum(1 for name in files if name.startswith("W"))
            return cls(
                weights=tuple(data[f"W{i}"] for i in range(n_layers)),
                biases=tuple(data[f"b{i}"] for i in range(n_layers)),
                input_mean=data["input_mean"],
                input_std=data["input_std"],
                feature_scale=data["feature_scale"],
                increment_scale=data["increment_scale"],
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

    @property
    def training_record(self) -> dict[str, Any]:
        """What the student learnt from, for the leaderboard's training columns (any
        agent may offer this mapping, :class:`agents.base.Predictor`): its expert labels,
        DAgger's wall-clock and seed."""
        metadata = self.policy.metadata
        seed = (metadata.get("config") or {}).get("seed")
        return {
            "samples": metadata.get("expert_samples"),
            "samples_kind": "expert labels",
            "wall_clock_s": metadata.get("wall_clock_s"),
            "seeds": [] if seed is None else [int(seed)],
            "seed_kind": "training",
        }

    def predict(
        self,
        observation: Mapping[str, Any],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Actions ``(10,)`` or ``(n_envs, 10)`` float32 in [-1, 1]."""
        expected = self.policy.input_mean.shape[0]
        given = (
            np.shape(observation["observation"])[-1] + 2 * np.shape(observation["desired_goal"])[-1]
        )
        if given != expected:
            raise ValueError(
                f"the policy takes {expected} inputs (observation + desired_goal + tracking "
                f"error), got {given}: was it distilled on a task with another goal size?"
            )
        return self.policy(observation), state


@dataclass(frozen=True)
class DistillConfig:
    """DAgger's budget and the student's training.

    Attributes:
        episodes: episodes per iteration (one vector-env block of this many arms).
        iterations: DAgger iterations after the expert's own rollouts (0: plain
            behaviour cloning).
        hidden: hidden layer widths. 128-128 is as close to the expert on the held-out
            targets as 256-256 was (0.036-0.044 cm IQM against 0.035-0.043 cm, five
            seeds each) at 0.43x its weights' bytes, which set the control step's time
            once a physics step has evicted them from the caches; it is further off
            the U letter (docs/datasets.md).
        epochs: passes over the aggregated labels after each iteration.
        batch_size: minibatch size.
        learning_rate: Adam's step size.
        seed: torch's seed and the first reset seed (iteration ``i`` resets arms
            ``seed + i * episodes, ...``).
    """

    episodes: int = 32
    iterations: int = 4
    hidden: tuple[int, ...] = (128, 128)
    epochs: int = 60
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
) -> tuple[dict[str, Array32], FloatArray]:
    """One episode per arm from ``reset(seed=seed)``: the student acts (the expert if
    None) and the expert labels. Returns the visited states' arrays (``inputs``,
    ``features``, ``previous`` actions and the expert's ``labels``, ``(n, .)`` each) and
    the arms' final tracking errors ``(n_envs,)`` [m]."""
    obs, _ = envs.reset(seed=seed)
    starts = np.ones(envs.num_envs, dtype=bool)
    visited: dict[str, list[Array32]] = {
        name: [] for name in ("inputs", "features", "previous", "labels")
    }
    info: dict[str, Any] = {}
    for _ in range(n_steps):
        label, _ = expert.predict(obs, episode_start=starts, deterministic=True)
        inputs, features, previous = _student_arrays(obs)
        visited["inputs"].append(inputs)
        visited["features"].append(features)
        visited["previous"].append(previous)
        visited["labels"].append(np.asarray(label, np.float32))
        action = label if student is None else student(obs)
        obs, _, _, _, info = envs.step(np.asarray(action, np.float32))
        starts = np.zeros(envs.num_envs, dtype=bool)
    arrays = {name: np.concatenate(values) for name, values in visited.items()}
    return arrays, np.asarray(info["tracking_error_m"])


def _fit(data: Mapping[str, Array32], config: DistillConfig) -> tuple[MLPPolicy, float]:
    """Train the student on all labels so far (PyTorch, Adam with a one-cycle step size,
    mean squared increment error in units of ``s_a``). Returns it and the last epoch's
    mean loss."""
    import torch

    torch.manual_seed(config.seed)
    inputs, features = data["inputs"], data["features"]
    increments = data["labels"] - data["previous"]
    mean = inputs.mean(axis=0, dtype=np.float64).astype(np.float32)
    std = (inputs.std(axis=0, dtype=np.float64) + 1e-6).astype(np.float32)
    feature_scale = (features.std(axis=0, dtype=np.float64) + 1e-6).astype(np.float32)
    increment_scale = (increments.std(axis=0, dtype=np.float64) + 1e-6).astype(np.float32)
    x = torch.as_tensor((inputs - mean) / std, dtype=torch.float32)
    z = torch.as_tensor(features / feature_scale, dtype=torch.float32)
    y = torch.as_tensor(increments / increment_scale, dtype=torch.float32)
    n_z = z.shape[1]
    sizes = [x.shape[1], *config.hidden, ACTION_DIM * n_z]
    layers = [torch.nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    with torch.no_grad():  # small initial gains: the first increments stay small
        layers[-1].weight.mul_(0.1)
        layers[-1].bias.zero_()
    modules: list[torch.nn.Module] = []
    for layer in layers[:-1]:
        modules += [layer, torch.nn.Tanh()]
    network = torch.nn.Sequential(*modules, layers[-1])
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    n_batches = -(-len(x) // config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=config.learning_rate, total_steps=config.epochs * n_batches
    )
    generator = torch.Generator().manual_seed(config.seed)
    loss_sum = 0.0
    for _ in range(config.epochs):
        loss_sum = 0.0
        for batch in torch.randperm(len(x), generator=generator).split(config.batch_size):
            optimizer.zero_grad()
            gains = network(x[batch]).view(-1, ACTION_DIM, n_z)
            predicted = torch.einsum("baz,bz->ba", gains, z[batch])
            loss = torch.mean((predicted - y[batch]) ** 2)
            loss.backward()
            optimizer.step()
            schedule.step()
            loss_sum += loss.item() * len(batch)
    student = MLPPolicy(
        weights=tuple(layer.weight.detach().numpy().T.copy() for layer in layers),
        biases=tuple(layer.bias.detach().numpy().copy() for layer in layers),
        input_mean=mean,
        input_std=std,
        feature_scale=feature_scale,
        increment_scale=increment_scale,
    )
    return student, loss_sum / len(x)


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
    visited: list[dict[str, Array32]] = []
    records: list[dict[str, Any]] = []
    student: MLPPolicy | None = None
    try:
        for iteration in range(config.iterations + 1):
            seed = config.seed + iteration * config.episodes
            arrays, final = _rollout(envs, expert, student, seed, n_steps)
            visited.append(arrays)
            data = {name: np.concatenate([v[name] for v in visited]) for name in arrays}
            student, loss = _fit(data, config)
            record = {
                "iteration": iteration,
                "actor": "expert" if iteration == 0 else "student",
                "reset_seeds": [seed, seed + config.episodes - 1],
                "rollout_final_error_m_median": float(np.median(final)),
                "expert_samples": int(len(data["labels"])),
                "training_loss": loss,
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
        student.weights,
        student.biases,
        student.input_mean,
        student.input_std,
        student.feature_scale,
        student.increment_scale,
        metadata,
    )
