"""``train_rl``: one SB3 run (PPO, SAC or TD3) on one task, written to a run folder
(resumable); ``train_ppo`` is ``train_rl("ppo", ...)``.

Off-policy runs (SAC, TD3) keep their replay buffer beside the newest checkpoint and,
once complete, beside the final model only, so ``resume`` continues from the same
buffer; on the goal-conditioned task (``target="random"``) they relabel with SB3's
``HerReplayBuffer`` (its defaults: ``future`` goals, 4 per transition) unless the
hyperparameters say ``her: false``.
"""

from __future__ import annotations

import dataclasses
import json
import time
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
    TASKS,
    algo_kwargs,
    load_hyperparams,
    normalize_kwargs,
)
from agents.rl.hyperparams import hyperparams_path as hyperparams_path_of
from agents.rl.run import (
    CHECKPOINT_DIR,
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
)
from soft_shape_envs import ENV_ID, MAX_EPISODE_STEPS
from soft_shape_envs.provenance import (
    atomic_write_bytes,
    git_commit,
    json_ready,
    package_versions,
    write_json,
)


def train_ppo(
    target: str,
    timesteps: int,
    seed: int,
    n_envs: int,
    out_dir: Path | str,
    hyperparams_path: Path | str | None = None,
    **options: Any,
) -> Path:
    """:func:`train_rl` with PPO (``softarm train-ppo``)."""
    return train_rl("ppo", target, timesteps, seed, n_envs, out_dir, hyperparams_path, **options)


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
    if target not in TASKS:
        raise ValueError(f"target must be one of {TASKS}, got {target!r}")
    if vector not in VECTOR_MODES:
        raise ValueError(f"vector must be one of {VECTOR_MODES}, got {vector!r}")
    for name, value in (("timesteps", timesteps), ("n_envs", n_envs)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive integer of env steps, got {value!r}")


def check_her_start(
    algo: str,
    target: str,
    hyperparams: Mapping[str, Any],
    n_envs: int,
    env_kwargs: Mapping[str, Any] | None = None,
) -> None:
    """``ValueError`` if HER relabels (an off-policy algorithm on the goal task, unless
    ``her`` is false) and ``learning_starts`` does not exceed one episode of every arm:
    HER samples finished episodes only."""
    if algo == "ppo" or not hyperparams.get("her", target == "random"):
        return
    episode = int((env_kwargs or {}).get("max_episode_steps", MAX_EPISODE_STEPS))
    starts = int(hyperparams.get("learning_starts", 100))  # SB3's default
    if starts <= n_envs * episode:
        raise ValueError(
            f"learning_starts {starts} must exceed n_envs x episode length = {n_envs} x "
            f"{episode} with HER (it samples only finished episodes); raise learning_starts "
            "in the hyperparameters"
        )


def train_rl(
    algo: str,
    target: str,
    timesteps: int,
    seed: int,
    n_envs: int,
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
    docstring; ``algo`` is ``"ppo"``, ``"sac"`` or ``"td3"``).

    Reproducible from ``seed``: ``set_random_seed(seed)`` seeds Python, numpy and torch;
    training env ``i`` resets with ``seed + i`` and the evaluation env with
    ``seed + EVAL_SEED_OFFSET``. (``SubprocVecEnv`` runs are reproducible too: each
    worker steps only its own env.)

    Args:
        algo: the SB3 algorithm (:data:`agents.rl.hyperparams.ALGORITHMS`).
        target: the task, ``"tip"``, ``"C"``, ``"S"``, ``"U"`` or ``"random"``.
        timesteps: training budget in env steps (rounded up to whole rollouts of
            ``n_steps * n_envs``).
        seed: the run's seed.
        n_envs: parallel envs (arms).
        out_dir: the run folder (created).
        hyperparams: overrides merged over the task's entry of ``hyperparams_path``.
        env_kwargs: extra ``gym.make`` kwargs, e.g. ``n_elements``, ``max_episode_steps``.
        progress_bar: a tqdm bar over env steps on stderr.
        eval_freq: env steps between deterministic evaluations (the learning curve).
        checkpoint_freq: env steps between checkpoints.
        n_eval_episodes: episodes per evaluation; default 1 for fixed targets (env and
            policy are deterministic, more would repeat it) and 5 for ``"random"``.
        hyperparams_path: the YAML file of hyperparameters keyed by task (default the
            shipped ``agents/rl/hyperparams/<algo>.yml``).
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
    check_training_arguments(algo, target, timesteps, n_envs, vector, eval_freq, checkpoint_freq)
    if hyperparams_path is None:
        hyperparams_path = hyperparams_path_of(algo)
    out = Path(out_dir)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run")
    if (out / MODEL_FILE).exists() and not (overwrite or resume):
        raise ValueError(
            f"{out} already holds a trained model; pass overwrite=True (--overwrite) to "
            f"replace it or resume=True (--resume) to train it further"
        )
    resolved = load_hyperparams(target, hyperparams_path, hyperparams, algo)
    check_her_start(algo, target, resolved, n_envs, env_kwargs)
    if overwrite:  # the replaced run's final files must not stand beside the new record
        for name in (MODEL_FILE, VECNORMALIZE_FILE, REPLAY_BUFFER_FILE):
            (out / name).unlink(missing_ok=True)
    env_kwargs = dict(env_kwargs or {})
    if target == "random":  # the goal task never trains on the 20 held-out targets
        env_kwargs.setdefault("random_target_split", "train")
    if n_eval_episodes is None:
        n_eval_episodes = 5 if target == "random" else 1
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)

    config = {
        "algo": algo,
        "env_id": ENV_ID,
        "target": target,
        "env_kwargs": env_kwargs,
        "policy": "MultiInputPolicy",
        "n_envs": n_envs,
        "vector": vector,
        "vec_env": VEC_ENV_NAMES[vector] if vector != "subproc" or n_envs > 1 else "DummyVecEnv",
        "hyperparams": resolved,
        "hyperparams_path": str(hyperparams_path),
        "eval_freq": eval_freq,
        "n_eval_episodes": n_eval_episodes,
        "checkpoint_freq": checkpoint_freq,
        "torch_threads": torch_threads,
    }
    document: dict[str, Any] = {
        "format": RUN_FORMAT,
        "format_version": RUN_FORMAT_VERSION,
        "status": "running",
        "seed": seed,
        "config": config,
        "budget": {"timesteps": timesteps},
        "commit": git_commit(),
        "versions": package_versions(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "learning_curve": [],
    }
    point = _resume_point(out, config, seed, timesteps, algo) if resume else None
    if point is not None:
        document = _resumed_document(out, point, config, timesteps)

    normalize = normalize_kwargs(resolved)
    venv = _vec_env(target, env_kwargs, n_envs, seed, vector)
    if point is None:
        train_env = VecNormalize(venv, **normalize)
    else:
        train_env = VecNormalize.load(str(point.normalizer_path), venv)
        train_env.training = True
    eval_env = VecNormalize(
        _vec_env(target, env_kwargs, 1, seed + EVAL_SEED_OFFSET),
        **{**normalize, "norm_reward": False},
        training=False,
    )
    start = time.perf_counter()
    previous_wall_clock_s = point.wall_clock_s if point else 0.0
    previous_eval_s = point.eval_wall_clock_s if point else 0.0
    algorithm = ALGORITHM_CLASSES[algo]
    off_policy = algo in OFF_POLICY
    action_shape = train_env.action_space.shape or (0,)
    sb3_kwargs = algo_kwargs(algo, resolved, target == "random", n_actions=int(action_shape[0]))
    try:
        if point is None:
            model = algorithm(
                "MultiInputPolicy",
                train_env,
                seed=seed,
                tensorboard_log=str(out / "tb"),
                verbose=verbose,
                device="cpu",
                **sb3_kwargs,
            )
        else:
            model = algorithm.load(
                point.model_path,
                env=train_env,
                device="cpu",
                tensorboard_log=str(out / "tb"),
                verbose=verbose,
            )
            if off_policy:
                assert point.replay_buffer_path is not None
                model.load_replay_buffer(point.replay_buffer_path)
        start_steps = int(model.num_timesteps)
        if point is None:
            # a new run is on record (its algo) before its first evaluation; a resumed
            # one keeps its record, whose status still offers its final model to --resume
            document["wall_clock_s"] = 0.0
            write_json(out / RUN_FILE, document, sort_keys=True)

        def write_progress() -> None:
            document["learning_curve"] = list(evaluation.curve)
            document["wall_clock_s"] = previous_wall_clock_s + time.perf_counter() - start
            write_json(out / RUN_FILE, document, sort_keys=True)
            if on_evaluation is not None:
                on_evaluation(list(evaluation.curve))

        evaluation = TrackingEvalCallback(
            eval_env,
            eval_freq=max(eval_freq // n_envs, 1),
            n_eval_episodes=n_eval_episodes,
            log_path=out,
            best_dir=out / "best",
            on_evaluation=write_progress,
        )
        if point is not None:
            evaluation.restore(out, point.curve)
        callbacks: list[BaseCallback] = [
            evaluation,
            RunCheckpoint(
                save_freq=max(checkpoint_freq // n_envs, 1),
                directory=out / CHECKPOINT_DIR,
                algo=algo,
                replay_buffer=off_policy,
            ),
        ]
        if progress_bar:
            callbacks.append(ProgressBar(f"{algo.upper()} {target} seed {seed}"))
        model.learn(
            total_timesteps=timesteps - start_steps,
            callback=CallbackList(callbacks),
            reset_num_timesteps=point is None,
        )
        wall_clock_s = time.perf_counter() - start
        RLAgent(model, train_env).save(out)
        if off_policy:
            atomic_write_bytes(out / REPLAY_BUFFER_FILE, model.save_replay_buffer)
    finally:
        train_env.close()
        eval_env.close()

    final = _final_evaluation(out, target, env_kwargs, seed, n_eval_episodes)
    # An EvalCallback evaluation at the last env step runs before the last rollout's
    # update; the final point is the saved model, evaluated by the project's evaluator.
    curve = [p for p in evaluation.curve if p["env_steps"] != model.num_timesteps]
    curve.append({"env_steps": int(model.num_timesteps), **final["curve_point"], "final": True})
    train_s = wall_clock_s - evaluation.eval_time_s
    trained_steps = model.num_timesteps - start_steps
    document.update(
        status="complete",
        wall_clock_s=previous_wall_clock_s + wall_clock_s,
        eval_wall_clock_s=previous_eval_s + evaluation.eval_time_s,
        env_steps_per_s=trained_steps / train_s if train_s > 0 else None,
        learning_curve=curve,
        final_evaluation=final["summary"],
    )
    document["budget"]["env_steps"] = int(model.num_timesteps)
    write_json(out / RUN_FILE, document, sort_keys=True)
    # complete: resume starts from the final model and its buffer, not a checkpoint's
    for buffer in CheckpointFiles.replay_buffers(out / CHECKPOINT_DIR, algo):
        buffer.unlink()
    return out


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
    previous["config"].setdefault("algo", "ppo")  # runs from before SAC and TD3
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
    for model in (out / CHECKPOINT_DIR).glob(f"{algo}_*_steps.zip"):
        label = model.stem.split("_")[1]
        if not label.isdigit():
            continue
        files = CheckpointFiles.of(out / CHECKPOINT_DIR, algo, label)
        buffer = files.replay_buffer if off_policy else None
        if files.normalizer.is_file() and (buffer is None or buffer.is_file()):
            candidates.append((int(label), model, files.normalizer, buffer))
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
