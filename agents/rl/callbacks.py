"""SB3 callbacks of an RL run: a progress bar, the tracking-error evaluation and the
checkpoints."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.vec_env import VecNormalize

from agents.rl.agent import RLAgent, save_normalizer
from agents.rl.run import EVALUATIONS_FILE, CheckpointFiles
from soft_shape_envs.provenance import atomic_write_bytes


class ProgressBar(BaseCallback):
    """A plain tqdm bar over env steps (SB3's own needs ``rich``)."""

    def __init__(self, description: str) -> None:
        super().__init__()
        self._description = description
        self._bar: Any = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        total = self.locals["total_timesteps"] - self.model.num_timesteps
        self._bar = tqdm(total=total, unit="step", desc=self._description, smoothing=0.1)

    def _on_step(self) -> bool:
        self._bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


class TrackingEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also records the final tracking error of each
    evaluation episode (the task's metric), keeps the learning curve, logs it to
    TensorBoard and saves the model with the lowest error (with its VecNormalize).

    ``clock`` gives the run's wall-clock so far (s, resumed sessions included); each
    curve point records it after its evaluation as ``wall_clock_s``, so a checkpoint
    exported on its own (``export_run(..., env_steps=...)``) keeps its training time.
    """

    def __init__(
        self,
        eval_env: VecNormalize,
        eval_freq: int,
        n_eval_episodes: int,
        log_path: Path,
        best_dir: Path,
        on_evaluation: Any,
        clock: Callable[[], float] | None = None,
    ) -> None:
        super().__init__(
            eval_env,
            n_eval_episodes=n_eval_episodes,
            eval_freq=eval_freq,
            log_path=str(log_path),
            deterministic=True,
            verbose=0,
        )
        self._final_errors: list[float] = []
        self._best_dir = best_dir
        self._on_evaluation = on_evaluation
        self._clock = clock
        self.best_error_m = float("inf")
        self.curve: list[dict[str, Any]] = []
        self.eval_time_s = 0.0

    def restore(self, out: Path, curve: list[dict[str, Any]]) -> None:
        """Continue the learning curve and ``evaluations.npz`` of a resumed run."""
        self.curve = list(curve)
        self.best_error_m = min((p["final_error_m"] for p in curve), default=float("inf"))
        path = out / EVALUATIONS_FILE
        if not path.is_file() or not curve:
            return
        with np.load(path) as saved:
            keep = saved["timesteps"] <= curve[-1]["env_steps"]
            self.evaluations_timesteps = saved["timesteps"][keep].tolist()
            self.evaluations_results = saved["results"][keep].tolist()
            self.evaluations_length = saved["ep_lengths"][keep].tolist()
            if "successes" in saved:
                self.evaluations_successes = saved["successes"][keep].tolist()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if locals_["done"]:
            self._final_errors.append(float(locals_["info"]["tracking_error_m"]))

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        self._final_errors = []
        start = time.perf_counter()
        continue_training = super()._on_step()
        errors = np.array(self._final_errors)
        point = {
            "env_steps": int(self.num_timesteps),
            "final_error_m": float(errors.mean()),
            "final_error_m_std": float(errors.std()),
            "success_rate": float(np.mean(self._is_success_buffer or [False])),
            "episode_return": float(self.last_mean_reward),
            "episodes": len(errors),
        }
        if self._clock is not None:
            point["wall_clock_s"] = float(self._clock())
        self.curve.append(point)
        self.logger.record("eval/final_tracking_error_m", point["final_error_m"])
        self.logger.dump(self.num_timesteps)
        if point["final_error_m"] < self.best_error_m:
            self.best_error_m = point["final_error_m"]
            normalizer = self.eval_env
            assert isinstance(normalizer, VecNormalize)
            RLAgent(self.model, normalizer).save(self._best_dir)  # type: ignore[arg-type]
        self.eval_time_s += time.perf_counter() - start
        self._on_evaluation()
        return continue_training


class RunCheckpoint(BaseCallback):
    """Every ``save_freq`` calls, a checkpoint ``resume`` can start from (the file names
    of :class:`~agents.rl.run.CheckpointFiles`), each file written atomically.

    Unlike SB3's ``CheckpointCallback`` it keeps the replay buffer of the newest
    checkpoint only: SAC's 300k-transition buffer is 354 MB, 2.1 GB per run at SB3's
    one per checkpoint. Older checkpoints keep their model and VecNormalize statistics
    (for evaluation), so the newest is the only one that resumes off-policy. The model
    is written last: a checkpoint whose ``.zip`` exists is whole.
    """

    def __init__(self, save_freq: int, directory: Path, algo: str, replay_buffer: bool) -> None:
        super().__init__()
        self._save_freq = save_freq
        self._directory = directory
        self._algo = algo
        self._replay_buffer = replay_buffer

    def _on_step(self) -> bool:
        if self.n_calls % self._save_freq == 0:
            self._save()
        return True

    def _save(self) -> None:
        files = CheckpointFiles.of(self._directory, self._algo, self.num_timesteps)
        if self._replay_buffer:
            atomic_write_bytes(files.replay_buffer, self.model.save_replay_buffer)  # type: ignore[attr-defined]
        normalizer = self.model.get_vec_normalize_env()
        if normalizer is not None:
            save_normalizer(files.normalizer, normalizer)
        atomic_write_bytes(files.model, self.model.save)
        for older in CheckpointFiles.replay_buffers(self._directory, self._algo):
            if older != files.replay_buffer:
                older.unlink()
