"""``train_rl``: one SB3 run (PPO, SAC or TD3) on one task, written to a run folder
(resumable), in phases after RL Zoo's ``ExperimentManager``: :func:`plan_run` (the
configuration, a :class:`TrainingConfig` resolved and checked into a :class:`RunPlan`),
then :class:`RLExperiment`'s envs, model, learning, saving and final evaluation.
``train_ppo`` is the deprecated former name of ``train_rl("ppo", ...)``.

Off-policy runs (SAC, TD3) keep their replay buffer beside the newest checkpoint and,
once complete, beside the final model only, so ``resume`` continues from the same
buffer; on the goal-conditioned task (``target="random"``) they relabel with SB3's
``HerReplayBuffer`` (its defaults: ``future`` goals, 4 per transition) unless the
hyperparameters say ``her: false``.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecNormalize

from agents.rl.agent import ALGORITHM_CLASSES, RLAgent
from agents.rl.callbacks import ProgressBar, RunCheckpoint, TrackingEvalCallback
from agents.rl.envs import (
    EVAL_SEED_OFFSET,
    VEC_ENV_NAMES,
    _vec_env,
    make_env,
)
from agents.rl.hyperparams import (
    OFF_POLICY,
    POLICY,
    ResolvedHyperparams,
    algo_kwargs,
    check_her_start,
    normalize_kwargs,
    resolve_entry,
)
from agents.rl.hyperparams import hyperparams_path as hyperparams_path_of
from agents.rl.run import (
    BEST_DIR,
    CHECKPOINT_DIR,
    EVALUATIONS_FILE,
    MODEL_FILE,
    REPLAY_BUFFER_FILE,
    RUN_FILE,
    RUN_FORMAT,
    RUN_FORMAT_VERSION,
    VECNORMALIZE_FILE,
    VECTOR_MODES,
    CheckpointFiles,
    RLRunError,
    VectorMode,
    read_run,
    run_algo,
)
from soft_shape_envs import ENV_ID
from soft_shape_envs.provenance import (
    atomic_write_bytes,
    git_commit,
    json_ready,
    package_versions,
    write_json,
)
from soft_shape_envs.tasks import GOAL_TASK, task_names


def check_training_arguments(
    algo: str,
    target: str,
    timesteps: int,
    n_envs: int,
    vector: str = "native",
    eval_freq: int = 10_000,
    checkpoint_freq: int = 50_000,
) -> None:
    """``ValueError`` naming the first of :func:`train_rl`'s arguments that is bad (the
    tuner checks its trials' arguments with it before it opens a study)."""
    if algo not in ALGORITHM_CLASSES:
        raise ValueError(f"algo must be one of {tuple(ALGORITHM_CLASSES)}, got {algo!r}")
    if target not in task_names():
        raise ValueError(f"target must be one of {task_names()}, got {target!r}")
    if vector not in VECTOR_MODES:
        raise ValueError(f"vector must be one of {VECTOR_MODES}, got {vector!r}")
    for name, value in (("timesteps", timesteps), ("n_envs", n_envs)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer of env steps, got {value!r}")


@dataclasses.dataclass(frozen=True)
class TrainingConfig:
    """The arguments of one run (:func:`train_rl` documents each field).

    ``timesteps`` and ``n_envs`` may be None: the hyperparameter file's ``n_timesteps``
    and ``n_envs`` (RL Zoo's keys), else an error and 1 env.
    """

    algo: str
    target: str
    timesteps: int | None
    seed: int
    n_envs: int | None
    out_dir: Path
    hyperparams_path: Path | str | None = None
    hyperparams: Mapping[str, Any] | None = None
    env_kwargs: Mapping[str, Any] | None = None
    progress_bar: bool = True
    eval_freq: int = 10_000
    checkpoint_freq: int = 50_000
    n_eval_episodes: int | None = None
    overwrite: bool = False
    torch_threads: int | None = 1
    verbose: int = 0
    vector: VectorMode = "native"
    resume: bool = False
    on_evaluation: Callable[[list[dict[str, Any]]], None] | None = None


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """A :class:`TrainingConfig` resolved against its hyperparameter file and checked:
    everything the run records in ``run.json``'s ``config``."""

    config: TrainingConfig
    timesteps: int
    n_envs: int
    hyperparams: dict[str, Any]
    hyperparams_path: Path
    env_kwargs: dict[str, Any]
    n_eval_episodes: int

    @property
    def off_policy(self) -> bool:
        return self.config.algo in OFF_POLICY

    def record(self) -> dict[str, Any]:
        """``run.json``'s ``config``."""
        config, vector = self.config, self.config.vector
        single = vector == "subproc" and self.n_envs == 1
        return {
            "algo": config.algo,
            "env_id": ENV_ID,
            "target": config.target,
            "env_kwargs": self.env_kwargs,
            "policy": POLICY,
            "n_envs": self.n_envs,
            "vector": vector,
            "vec_env": "DummyVecEnv" if single else VEC_ENV_NAMES[vector],
            "hyperparams": self.hyperparams,
            "hyperparams_path": str(self.hyperparams_path),
            "eval_freq": config.eval_freq,
            "n_eval_episodes": self.n_eval_episodes,
            "checkpoint_freq": config.checkpoint_freq,
            "torch_threads": config.torch_threads,
        }


def plan_run(config: TrainingConfig) -> RunPlan:
    """The configuration phase: read the hyperparameters, fill the file's defaults in
    and check everything before a file is written (``ValueError`` naming what is bad)."""
    if config.algo not in ALGORITHM_CLASSES:
        raise ValueError(f"algo must be one of {tuple(ALGORITHM_CLASSES)}, got {config.algo!r}")
    path = Path(config.hyperparams_path or hyperparams_path_of(config.algo))
    entry = resolve_entry(config.target, path, config.hyperparams, config.algo)
    timesteps = config.timesteps if config.timesteps is not None else entry.n_timesteps
    if timesteps is None:
        raise ValueError(f"{path}: no n_timesteps for {config.target}; pass timesteps")
    n_envs = config.n_envs if config.n_envs is not None else _default_n_envs(config, entry)
    check_training_arguments(
        config.algo, config.target, timesteps, n_envs, config.vector, config.eval_freq,
        config.checkpoint_freq,
    )  # fmt: skip
    if config.resume and config.overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run")
    out = Path(config.out_dir)
    if (out / MODEL_FILE).exists() and not (config.overwrite or config.resume):
        raise ValueError(
            f"{out} already holds a trained model; pass overwrite=True (--overwrite) to "
            f"replace it or resume=True (--resume) to train it further"
        )
    env_kwargs = {**entry.env_kwargs, **dict(config.env_kwargs or {})}
    if config.target == GOAL_TASK:  # the goal task never trains on the held-out targets
        env_kwargs.setdefault("random_target_split", "train")
    check_her_start(config.algo, config.target, entry.hyperparams, n_envs, env_kwargs)
    episodes = config.n_eval_episodes
    if episodes is None:
        episodes = 5 if config.target == GOAL_TASK else 1
    return RunPlan(config, timesteps, n_envs, entry.hyperparams, path, env_kwargs, episodes)


def _default_n_envs(config: TrainingConfig, entry: ResolvedHyperparams) -> int:
    """A resumed run's own number of envs, else the file's ``n_envs``, else 1."""
    record = Path(config.out_dir) / RUN_FILE
    if config.resume and record.is_file():
        recorded = (read_run(record.parent).get("config") or {}).get("n_envs")
        if isinstance(recorded, int):
            return recorded
    return entry.n_envs or 1


class RLExperiment:
    """One run of :func:`train_rl`, phase by phase (after RL Zoo's ``ExperimentManager``):
    :meth:`start` (the run record, or the state a resumed run continues from),
    :meth:`make_envs`, :meth:`make_model`, :meth:`learn`, :meth:`save` and
    :meth:`finish` (the final evaluation through the project's evaluator)."""

    def __init__(self, plan: RunPlan) -> None:
        self.plan = plan
        self.config = plan.config
        self.out = Path(plan.config.out_dir)
        self.point: _ResumePoint | None = None
        self.document: dict[str, Any] = {}
        self.evaluation: TrackingEvalCallback | None = None
        self.start_steps = 0
        self.wall_clock_s = 0.0

    def run(self) -> Path:
        """All phases; the envs are closed whatever happens."""
        self.start()
        train_env, eval_env = self.make_envs()
        try:
            model = self.make_model(train_env)
            self.learn(model, eval_env)
            self.save(model, train_env)
        finally:
            train_env.close()
            eval_env.close()
        self.finish(model)
        return self.out

    def start(self) -> None:
        """Seed everything, clear a replaced run's files and open the run record."""
        config, out = self.config, self.out
        if config.overwrite:  # the replaced run's files must not stand beside the new record
            for name in (MODEL_FILE, VECNORMALIZE_FILE, REPLAY_BUFFER_FILE, EVALUATIONS_FILE):
                (out / name).unlink(missing_ok=True)
            # its checkpoints too: a later resume would continue the old run under the new
            # record, whose learning curve and wall-clock start again from nothing
            for checkpoint in (out / CHECKPOINT_DIR).glob("*"):
                checkpoint.unlink()
            shutil.rmtree(out / BEST_DIR, ignore_errors=True)  # the old run's best policy
        if config.torch_threads is not None:
            torch.set_num_threads(config.torch_threads)
        out.mkdir(parents=True, exist_ok=True)
        set_random_seed(config.seed)
        record = self.plan.record()
        if config.resume:
            self.point = _resume_point(out, record, config.seed, self.plan.timesteps, config.algo)
            self.document = _resumed_document(out, self.point, record, self.plan.timesteps)
            return
        self.document = {
            "format": RUN_FORMAT,
            "format_version": RUN_FORMAT_VERSION,
            "status": "running",
            "seed": config.seed,
            "config": record,
            "budget": {"timesteps": self.plan.timesteps},
            "commit": git_commit(),
            "versions": package_versions(),
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "learning_curve": [],
        }

    def make_envs(self) -> tuple[VecNormalize, VecNormalize]:
        """The normalised training envs (a resumed run's statistics) and evaluation env."""
        plan, config = self.plan, self.config
        normalize = normalize_kwargs(plan.hyperparams)
        venv = _vec_env(config.target, plan.env_kwargs, plan.n_envs, config.seed, config.vector)
        if self.point is None:
            train_env = VecNormalize(venv, **normalize)
        else:
            train_env = VecNormalize.load(str(self.point.normalizer_path), venv)
            train_env.training = True
        eval_env = VecNormalize(
            _vec_env(config.target, plan.env_kwargs, 1, config.seed + EVAL_SEED_OFFSET),
            **{**normalize, "norm_reward": False},
            training=False,
        )
        return train_env, eval_env

    def make_model(self, train_env: VecNormalize) -> Any:
        """A new SB3 model, or the resumed one with its replay buffer."""
        config, point = self.config, self.point
        algorithm = ALGORITHM_CLASSES[config.algo]
        common = {
            "device": "cpu",
            "tensorboard_log": str(self.out / "tb"),
            "verbose": config.verbose,
        }
        if point is not None:
            model = algorithm.load(point.model_path, env=train_env, **common)
            if self.plan.off_policy:
                assert point.replay_buffer_path is not None
                model.load_replay_buffer(point.replay_buffer_path)
            self.start_steps = int(model.num_timesteps)
            return model
        shape = train_env.action_space.shape or (0,)
        sb3_kwargs = algo_kwargs(
            config.algo, self.plan.hyperparams, config.target == GOAL_TASK, int(shape[0])
        )
        model = algorithm(POLICY, train_env, seed=config.seed, **common, **sb3_kwargs)
        # a new run is on record (its algo) before its first evaluation; a resumed one
        # keeps its record, whose status still offers its final model to --resume
        self.document["wall_clock_s"] = 0.0
        write_json(self.out / RUN_FILE, self.document, sort_keys=True)
        return model

    def learn(self, model: Any, eval_env: VecNormalize) -> None:
        """``model.learn`` up to the budget, with evaluations, checkpoints and the bar."""
        config, plan, point = self.config, self.plan, self.point
        previous_s = point.wall_clock_s if point else 0.0
        start = time.perf_counter()

        def clock() -> float:
            return previous_s + time.perf_counter() - start

        def write_progress() -> None:
            assert self.evaluation is not None
            self.document["learning_curve"] = list(self.evaluation.curve)
            self.document["wall_clock_s"] = clock()
            write_json(self.out / RUN_FILE, self.document, sort_keys=True)
            if config.on_evaluation is not None:
                config.on_evaluation(list(self.evaluation.curve))

        self.evaluation = TrackingEvalCallback(
            eval_env,
            eval_freq=max(config.eval_freq // plan.n_envs, 1),
            n_eval_episodes=plan.n_eval_episodes,
            log_path=self.out,
            best_dir=self.out / BEST_DIR,
            on_evaluation=write_progress,
            clock=clock,
        )
        if point is not None:
            self.evaluation.restore(self.out, point.curve)
        callbacks: list[BaseCallback] = [
            self.evaluation,
            RunCheckpoint(
                save_freq=max(config.checkpoint_freq // plan.n_envs, 1),
                directory=self.out / CHECKPOINT_DIR,
                algo=config.algo,
                replay_buffer=plan.off_policy,
            ),
        ]
        if config.progress_bar:
            callbacks.append(
                ProgressBar(f"{config.algo.upper()} {config.target} seed {config.seed}")
            )
        model.learn(
            total_timesteps=plan.timesteps - self.start_steps,
            callback=CallbackList(callbacks),
            reset_num_timesteps=point is None,
        )
        self.wall_clock_s = time.perf_counter() - start

    def save(self, model: Any, train_env: VecNormalize) -> None:
        """The final model, its statistics and (off-policy) its replay buffer."""
        RLAgent(model, train_env).save(self.out)
        if self.plan.off_policy:
            atomic_write_bytes(self.out / REPLAY_BUFFER_FILE, model.save_replay_buffer)

    def finish(self, model: Any) -> None:
        """Evaluate the saved model and complete the run record."""
        config, point, evaluation = self.config, self.point, self.evaluation
        assert evaluation is not None
        final = _final_evaluation(
            self.out, config.target, self.plan.env_kwargs, config.seed, self.plan.n_eval_episodes
        )
        # An EvalCallback evaluation at the last env step runs before the last rollout's
        # update; the final point is the saved model, evaluated by the project's evaluator.
        steps = int(model.num_timesteps)
        wall_clock_s = (point.wall_clock_s if point else 0.0) + self.wall_clock_s
        curve = [p for p in evaluation.curve if p["env_steps"] != steps]
        curve.append(
            {
                "env_steps": steps,
                **final["curve_point"],
                "final": True,
                "wall_clock_s": wall_clock_s,
            }
        )
        train_s = self.wall_clock_s - evaluation.eval_time_s
        trained_steps = steps - self.start_steps
        self.document.update(
            status="complete",
            wall_clock_s=wall_clock_s,
            eval_wall_clock_s=(point.eval_wall_clock_s if point else 0.0) + evaluation.eval_time_s,
            env_steps_per_s=trained_steps / train_s if train_s > 0 else None,
            learning_curve=curve,
            final_evaluation=final["summary"],
        )
        self.document["budget"]["env_steps"] = steps
        write_json(self.out / RUN_FILE, self.document, sort_keys=True)
        # complete: resume starts from the final model and its buffer, not a checkpoint's
        for buffer in CheckpointFiles.replay_buffers(self.out / CHECKPOINT_DIR, config.algo):
            buffer.unlink()


def train_rl(
    algo: str,
    target: str,
    timesteps: int | None,
    seed: int,
    n_envs: int | None,
    out_dir: Path | str,
    hyperparams_path: Path | str | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    progress_bar: bool = True,
    eval_freq: int = 10_000,
    checkpoint_freq: int = 50_000,
    n_eval_episodes: int | None = None,
    overwrite: bool = False,
    torch_threads: int | None = 1,
    verbose: int = 0,
    vector: VectorMode = "native",
    resume: bool = False,
    on_evaluation: Callable[[list[dict[str, Any]]], None] | None = None,
) -> Path:
    """Train an SB3 algorithm on one task and write a run folder (see the package
    docstring; ``algo`` is ``"ppo"``, ``"sac"`` or ``"td3"``): :class:`RLExperiment`
    of :func:`plan_run` of these arguments as a :class:`TrainingConfig`.

    Reproducible from ``seed``: ``set_random_seed(seed)`` seeds Python, numpy and torch;
    training env ``i`` resets with ``seed + i`` and the evaluation env with
    ``seed + EVAL_SEED_OFFSET``. (``SubprocVecEnv`` runs are reproducible too: each
    worker steps only its own env.)

    Args:
        algo: the SB3 algorithm (:data:`agents.rl.hyperparams.ALGORITHMS`).
        target: the task, ``"tip"``, ``"C"``, ``"S"``, ``"U"`` or ``"random"``.
        timesteps: training budget in env steps (rounded up to whole rollouts of
            ``n_steps * n_envs``); None: the file's ``n_timesteps``.
        seed: the run's seed.
        n_envs: parallel envs (arms); None: the file's ``n_envs``, else 1.
        out_dir: the run folder (created).
        hyperparams_path: the RL Zoo file of hyperparameters keyed by task env id
            (default the shipped ``agents/rl/hyperparams/<algo>.yml``).
        hyperparams: overrides merged over the task's entry (RL Zoo's keys or the
            recorded form, :mod:`agents.rl.hyperparams`).
        env_kwargs: extra ``gym.make`` kwargs, e.g. ``n_elements``, ``max_episode_steps``,
            over the entry's ``env_kwargs``.
        progress_bar: a tqdm bar over env steps on stderr.
        eval_freq: env steps between deterministic evaluations (the learning curve).
        checkpoint_freq: env steps between checkpoints.
        n_eval_episodes: episodes per evaluation; default 1 for fixed targets (env and
            policy are deterministic, more would repeat it) and 5 for ``"random"``.
        overwrite: replace a model already in ``out_dir`` (otherwise ``ValueError``).
        torch_threads: ``torch.set_num_threads`` for this process (None: leave it).
        verbose: SB3 verbosity.
        vector: how the ``n_envs`` training envs run: ``"native"`` (default) all arms
            in one PyElastica memory block in this process (the env's native vector
            env); ``"split"`` one such batched env per core in worker processes;
            ``"subproc"`` one single env per ``SubprocVecEnv`` worker (``DummyVecEnv``
            when ``n_envs`` is 1). Every mode gives env ``i`` the same trajectory.
        resume: continue the run in ``out_dir`` up to ``timesteps`` env steps in all,
            from its newest state: the final model of a complete run or the newest
            checkpoint of an interrupted one (weights, optimiser state and
            normalisation statistics). The task, seed, envs and hyperparameters must
            be the run's own. The envs restart their episodes, so a resumed run is
            reproducible from its checkpoint but not bit-identical to an
            uninterrupted run; ``run.json`` lists every resumption.
        on_evaluation: called with the learning curve so far (points of ``env_steps``,
            ``final_error_m``, ...) after each evaluation, once it is on record in
            ``run.json``; an exception it raises stops training and propagates (the
            tuner prunes trials this way).

    Returns:
        ``out_dir``.
    """
    arguments = dict(locals())
    arguments["out_dir"] = Path(out_dir)
    return RLExperiment(plan_run(TrainingConfig(**arguments))).run()


def train_ppo(
    target: str,
    timesteps: int | None,
    seed: int,
    n_envs: int | None,
    out_dir: Path | str,
    hyperparams_path: Path | str | None = None,
    **options: Any,
) -> Path:
    """Deprecated: ``train_rl("ppo", ...)`` (the former name, kept one release)."""
    warnings.warn(
        'train_ppo is deprecated; use train_rl("ppo", ...)', DeprecationWarning, stacklevel=2
    )
    return train_rl("ppo", target, timesteps, seed, n_envs, out_dir, hyperparams_path, **options)


_RESUME_KEYS = (
    "algo",
    "env_id",
    "target",
    "env_kwargs",
    "policy",
    "n_envs",
    "vector",
    "hyperparams",
)
"""Config entries a resumed run must share with the run it continues."""


@dataclasses.dataclass(frozen=True)
class _ResumePoint:
    """The newest saved state of a run folder and the run's record up to it."""

    env_steps: int
    model_path: Path
    normalizer_path: Path
    replay_buffer_path: Path | None
    document: dict[str, Any]
    curve: list[dict[str, Any]]
    wall_clock_s: float
    eval_wall_clock_s: float


def _plain(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples become lists, and so on)."""
    return json.loads(json.dumps(json_ready(value)))


def _resume_point(
    out: Path, config: Mapping[str, Any], seed: int, timesteps: int, algo: str
) -> _ResumePoint:
    """Find what :func:`train_rl` resumes from, checking that the call matches the run."""
    previous = read_run(out)
    previous["config"]["algo"] = run_algo(previous)  # records from before SAC and TD3
    if previous.get("seed") != seed:
        raise ValueError(f"{out}: the run was trained with seed {previous.get('seed')}, not {seed}")
    for key in _RESUME_KEYS:
        theirs, ours = _plain(previous["config"].get(key)), _plain(config[key])
        if theirs != ours:
            raise ValueError(
                f"{out}: cannot resume with another {key}: the run has {theirs!r}, "
                f"this call {ours!r}"
            )
    off_policy = algo in OFF_POLICY
    candidates: list[tuple[int, Path, Path, Path | None]] = []
    if previous.get("status") == "complete":
        model, normalizer = out / MODEL_FILE, out / VECNORMALIZE_FILE
        buffer = out / REPLAY_BUFFER_FILE if off_policy else None
        if model.is_file() and normalizer.is_file() and (buffer is None or buffer.is_file()):
            candidates.append((int(previous["budget"]["env_steps"]), model, normalizer, buffer))
    for steps in CheckpointFiles.saved_steps(out / CHECKPOINT_DIR, algo):
        files = CheckpointFiles.of(out / CHECKPOINT_DIR, algo, steps)
        buffer = files.replay_buffer if off_policy else None
        if files.normalizer.is_file() and (buffer is None or buffer.is_file()):
            candidates.append((steps, files.model, files.normalizer, buffer))
    if not candidates:
        extra = f" and {algo}_replay_buffer_<steps>_steps.pkl" if off_policy else ""
        raise RLRunError(
            f"{out}: nothing to resume from: no {MODEL_FILE} of a complete run and no "
            f"checkpoints/{algo}_<steps>_steps.zip with its "
            f"{algo}_vecnormalize_<steps>_steps.pkl{extra} (a run killed before its first "
            f"checkpoint): start it again with overwrite=True (--overwrite)"
        )
    steps, model, normalizer, buffer = max(candidates, key=lambda c: c[0])
    if steps >= timesteps:
        raise ValueError(
            f"{out}: already trained for {steps} env steps; pass more timesteps than that to "
            f"train further"
        )
    curve = []
    for entry in previous.get("learning_curve", []):
        if entry["env_steps"] <= steps:
            curve.append({k: v for k, v in entry.items() if k != "final"})
    return _ResumePoint(
        env_steps=steps,
        model_path=model,
        normalizer_path=normalizer,
        replay_buffer_path=buffer,
        document=previous,
        curve=curve,
        wall_clock_s=float(previous.get("wall_clock_s") or 0.0),
        eval_wall_clock_s=float(previous.get("eval_wall_clock_s") or 0.0),
    )


def _resumed_document(
    out: Path, point: _ResumePoint, config: Mapping[str, Any], timesteps: int
) -> dict[str, Any]:
    """The run record of a resumed run: the previous one, marked running again."""
    document = dict(point.document)
    resumptions = list(document.get("resumed", []))
    resumptions.append(
        {
            "from_env_steps": point.env_steps,
            "from": point.model_path.relative_to(out).as_posix(),
            "commit": git_commit(),
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
    )
    document.update(
        status="running",
        config=dict(config),
        budget={"timesteps": timesteps},
        learning_curve=list(point.curve),
        resumed=resumptions,
        versions=package_versions(),
    )
    document.pop("final_evaluation", None)
    return document


def _final_evaluation(
    out: Path, target: str, env_kwargs: Mapping[str, Any], seed: int, episodes: int
) -> dict[str, Any]:
    """Evaluate the saved model through ``RLAgent.load`` and the project's evaluator."""
    from agents.evaluation import evaluate, summarise

    agent = RLAgent.load(out)
    env = make_env(target, env_kwargs)
    try:
        seeds = [seed + EVAL_SEED_OFFSET + i for i in range(episodes)]
        records = evaluate(agent, env, seeds)
    finally:
        env.close()
    summary = summarise(records)
    return {
        "summary": summary,
        "curve_point": {
            "final_error_m": summary["final_error_m"],
            "final_error_m_std": summary["final_error_m_std"],
            "success_rate": summary["success_rate"],
            "episode_return": summary["episode_return"],
            "episodes": summary["episodes"],
        },
    }
