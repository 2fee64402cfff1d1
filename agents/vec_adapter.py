"""Gymnasium vector envs as Stable-Baselines3 ``VecEnv``s.

- :class:`GymnasiumVecEnvAdapter` wraps any ``gymnasium.vector.VectorEnv`` with
  ``AutoresetMode.SAME_STEP`` (such as ``SoftArmShape-v0``'s native vector env) as an
  SB3 ``VecEnv``: SB3's conventions are auto-reset in the same step, the last
  observation of an ended episode in ``infos[i]["terminal_observation"]``,
  ``infos[i]["TimeLimit.truncated"]``, one info dict per env and dict observations as
  a dict of batched arrays.
- :class:`ProcessSplitVecEnv` runs several such batched envs in worker processes (one
  per core) and presents them as one ``VecEnv``: the native vector env removes the
  per-arm Python dispatch, the processes use every core.

Neither imports PyElastica: they see the arm only through gymnasium's API.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    CloudpickleWrapper,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)


def _unbatch_infos(info: dict[str, Any], n_envs: int) -> list[dict[str, Any]]:
    """Gymnasium vector info (dict of arrays + ``_key`` masks) -> one dict per env."""
    out: list[dict[str, Any]] = [{} for _ in range(n_envs)]
    for key, value in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = info.get(f"_{key}", np.ones(n_envs, dtype=np.bool_))
        nested = isinstance(value, dict)
        per_env = _unbatch_infos(value, n_envs) if nested else None
        for i in np.flatnonzero(mask):
            if per_env is not None:
                out[i][key] = per_env[i]
            else:
                item = value[i]
                out[i][key] = item.item() if isinstance(item, np.generic) else item
    return out


class GymnasiumVecEnvAdapter(VecEnv):
    """A gymnasium ``VectorEnv`` (``AutoresetMode.SAME_STEP``) as an SB3 ``VecEnv``.

    Args:
        venv: the vector env, e.g. ``gym.make_vec("SoftArmShape-v0", num_envs=8,
            vectorization_mode="vector_entry_point")``.

    Seeding follows SB3: ``seed(s)`` makes the next ``reset()`` seed env ``i`` with
    ``s + i``; the following resets (and autoresets) keep each env's generator.

    Like SB3's ``Monitor``, the info of an episode's last step holds
    ``info["episode"] = {"r": return, "l": length, "t": seconds since start}`` (no
    ``VecMonitor`` on top: ``EvalCallback`` needs the training and evaluation envs to
    have the same wrapper stack, and the evaluation env is a ``DummyVecEnv``).
    """

    def __init__(self, venv: gym.vector.VectorEnv[Any, Any, Any]) -> None:
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"GymnasiumVecEnvAdapter needs a vector env with autoreset_mode SAME_STEP "
                f"(SB3's convention), got {mode!r}"
            )
        self.venv = venv
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(venv.num_envs)
        self._lengths = np.zeros(venv.num_envs, dtype=np.int64)
        self._start = time.time()
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> VecEnvObs:
        seeds = self._seeds
        seed: Any = None if all(s is None for s in seeds) else list(seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.venv.reset(seed=seed, options=options)
        self.reset_infos = _unbatch_infos(info, self.num_envs)
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self._reset_seeds()
        self._reset_options()
        return obs  # type: ignore[no-any-return]

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async first"
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        n = self.num_envs
        infos = _unbatch_infos(info, n)
        dones = np.logical_or(terminated, truncated)
        self._returns += rewards
        self._lengths += 1
        for i in range(n):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        if dones.any():
            final_obs = info["final_obs"]
            final_infos = _unbatch_infos(info["final_info"], n)
            for j in np.flatnonzero(dones).tolist():
                # SB3: the info of a done step is the ended episode's; the returned
                # observation is already the next episode's first one
                self.reset_infos[j] = infos[j]
                time_limit = infos[j]["TimeLimit.truncated"]
                infos[j] = final_infos[j]
                infos[j]["terminal_observation"] = final_obs[j]
                infos[j]["TimeLimit.truncated"] = time_limit
                infos[j]["episode"] = {
                    "r": round(float(self._returns[j]), 6),
                    "l": int(self._lengths[j]),
                    "t": round(time.time() - self._start, 6),
                }
                self._returns[j] = 0.0
                self._lengths[j] = 0
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        # one batched env: an attribute is shared by every sub-env; the spaces of a
        # sub-env are the vector env's single_* spaces
        if attr_name in ("observation_space", "action_space"):
            attr_name = f"single_{attr_name}"
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError("set_attr on some sub-envs of a batched env is not supported")
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Calls the batched env's method once per requested index (e.g. HER's
        ``compute_reward``, which is batched already)."""
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs  # type: ignore[arg-type]


def _worker(remote: Any, parent_remote: Any, factory: CloudpickleWrapper) -> None:
    parent_remote.close()
    venv: VecEnv = factory.var()
    try:
        while True:
            command, data = remote.recv()
            if command == "step":
                venv.step_async(data)
                remote.send(venv.step_wait())
            elif command == "reset":
                seeds, options = data
                venv._seeds = seeds
                venv._options = options
                obs = venv.reset()
                remote.send((obs, venv.reset_infos))
            elif command == "spaces":
                remote.send((venv.num_envs, venv.observation_space, venv.action_space))
            elif command == "get_attr":
                remote.send(venv.get_attr(data))
            elif command == "set_attr":
                venv.set_attr(*data)
                remote.send(None)
            elif command == "env_method":
                name, args, kwargs = data
                remote.send(venv.env_method(name, *args, **kwargs))
            elif command == "close":
                venv.close()
                remote.close()
                break
            else:
                raise ValueError(f"unknown command {command!r}")
    except KeyboardInterrupt:
        pass


def _concat_obs(parts: list[Any]) -> Any:
    if isinstance(parts[0], dict):
        return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
    return np.concatenate(parts)


class ProcessSplitVecEnv(VecEnv):
    """Several batched SB3 ``VecEnv``s, each in its own process, as one ``VecEnv``.

    Args:
        factories: one callable per worker returning that worker's ``VecEnv`` (e.g. a
            :class:`GymnasiumVecEnvAdapter` of a native vector env); env indices run
            through the workers in order.
        start_method: multiprocessing start method (default ``forkserver`` where
            available, as SB3's ``SubprocVecEnv``).
    """

    def __init__(
        self, factories: Sequence[Callable[[], VecEnv]], start_method: str | None = None
    ) -> None:
        if not factories:
            raise ValueError("ProcessSplitVecEnv needs at least one factory")
        if start_method is None:
            methods = mp.get_all_start_methods()
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        context = mp.get_context(start_method)
        self._remotes, self._processes = [], []
        for factory in factories:
            remote, work_remote = context.Pipe()
            process = context.Process(  # type: ignore[attr-defined]
                target=_worker,
                args=(work_remote, remote, CloudpickleWrapper(factory)),
                daemon=True,
            )
            process.start()
            work_remote.close()
            self._remotes.append(remote)
            self._processes.append(process)
        for remote in self._remotes:
            remote.send(("spaces", None))
        spaces = [remote.recv() for remote in self._remotes]
        self._sizes = [size for size, _, _ in spaces]
        _, observation_space, action_space = spaces[0]
        self._offsets = np.cumsum([0, *self._sizes])
        self.closed = False
        super().__init__(int(self._offsets[-1]), observation_space, action_space)

    def _split(self, values: Sequence[Any]) -> list[list[Any]]:
        return [
            list(values[start:stop])
            for start, stop in zip(self._offsets[:-1], self._offsets[1:], strict=True)
        ]

    def reset(self) -> VecEnvObs:
        for remote, seeds, options in zip(
            self._remotes, self._split(self._seeds), self._split(self._options), strict=True
        ):
            remote.send(("reset", (seeds, options)))
        results = [remote.recv() for remote in self._remotes]
        self.reset_infos = [info for _, infos in results for info in infos]
        self._reset_seeds()
        self._reset_options()
        return _concat_obs([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        for remote, start, stop in zip(
            self._remotes, self._offsets[:-1], self._offsets[1:], strict=True
        ):
            remote.send(("step", actions[start:stop]))

    def step_wait(self) -> VecEnvStepReturn:
        results = [remote.recv() for remote in self._remotes]
        obs, rewards, dones, infos = zip(*results, strict=True)
        return (
            _concat_obs(list(obs)),
            np.concatenate(rewards),
            np.concatenate(dones),
            [info for part in infos for info in part],
        )

    def close(self) -> None:
        if self.closed:
            return
        for remote in self._remotes:
            remote.send(("close", None))
        for process in self._processes:
            process.join()
        self.closed = True

    def _by_worker(self, indices: VecEnvIndices) -> list[tuple[int, list[int]]]:
        wanted = list(self._get_indices(indices))
        out = []
        for worker, (start, stop) in enumerate(
            zip(self._offsets[:-1], self._offsets[1:], strict=True)
        ):
            local = [i - start for i in wanted if start <= i < stop]
            if local:
                out.append((worker, local))
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        out: list[Any] = []
        for worker, local in self._by_worker(indices):
            self._remotes[worker].send(("get_attr", attr_name))
            values = self._remotes[worker].recv()
            out.extend(values[i] for i in local)
        return out

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for worker, _ in self._by_worker(indices):
            self._remotes[worker].send(("set_attr", (attr_name, value)))
            self._remotes[worker].recv()

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        out: list[Any] = []
        for worker, local in self._by_worker(indices):
            self._remotes[worker].send(("env_method", (method_name, method_args, method_kwargs)))
            values = self._remotes[worker].recv()
            out.extend(values[i] for i in local)
        return out

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper[Any, Any, Any, Any]], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
