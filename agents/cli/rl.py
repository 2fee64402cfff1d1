"""``softarm`` subcommands of the RL baselines: train (train-ppo), tune and leaderboard.

torch and SB3 are imported inside the commands, so ``softarm --help`` stays instant
and works without the ``[rl]`` extra. RL run folders live at
``RL_ROOT/<algo>/<task>/seed_<seed>/`` (what ``softarm leaderboard`` looks for and where
it trains missing runs).
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from agents.cli.env import add_executor_options
from agents.cli.model import add_mpc_solver_option, mpc_solver
from agents.rl.run import VECTOR_MODES
from soft_shape_envs.tasks import HELDOUT_TASK, LEADERBOARD_TASKS, TASK_NAMES


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    if args.n_elements:
        kwargs["n_elements"] = args.n_elements
    if args.max_steps:
        kwargs["max_episode_steps"] = args.max_steps
    return kwargs


def _train_options(args: argparse.Namespace, algo: str = "ppo") -> dict[str, Any]:
    from agents.rl.hyperparams import hyperparams_path, resolve_hyperparams

    chosen = resolve_hyperparams(args.hyperparams) if args.hyperparams else hyperparams_path(algo)
    return {
        "hyperparams_path": chosen,
        "progress_bar": not args.no_progress,
        "eval_freq": args.eval_freq,
        "checkpoint_freq": args.checkpoint_freq,
        "vector": args.vector,
    }


def cmd_train(args: argparse.Namespace) -> int:
    """Train (or resume) one SB3 run (PPO, SAC or TD3) and print its final evaluation."""
    from agents.rl.run import read_run
    from agents.rl.training import train_rl

    algo = getattr(args, "algo", "ppo")
    out = train_rl(
        algo,
        args.target,
        args.timesteps,
        args.seed,
        args.n_envs,
        Path(args.out),
        env_kwargs=_env_kwargs(args),
        overwrite=args.overwrite,
        resume=args.resume,
        **_train_options(args, algo),
    )
    run = read_run(out)
    final = run["final_evaluation"]
    rate = run["env_steps_per_s"]
    print(
        f"{algo.upper()} on {args.target}, seed {args.seed}: {run['budget']['env_steps']} env "
        f"steps in "
        f"{run['wall_clock_s']:.1f} s ({'n/a' if rate is None else f'{rate:.0f}'} env steps/s "
        f"without evaluation); final error {final['final_error_m'] * 100:.2f} cm, success "
        f"{final['success_rate']:.2f} -> {out}"
    )
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """Run (or continue) an Optuna search and print its table's location and best trial."""
    from agents.cli.env import progress_printer
    from agents.experiments.tuning import TABLE_FILE, tune

    result = tune(
        args.algo,
        args.target,
        Path(args.out),
        n_trials=args.trials,
        timesteps=args.timesteps,
        seed=args.seed,
        n_envs=args.n_envs,
        hyperparams_path=args.hyperparams,
        env_kwargs=_env_kwargs(args),
        eval_freq=args.eval_freq,
        vector=args.vector,
        progress=progress_printer(f"tune {args.algo} {args.target}: trials"),
    )
    if result.best is None:
        print(f"no trial completed -> {result.out}")
        return 1
    print(
        f"best trial {result.best['number']}: {100 * result.best['score_m']:.2f} cm "
        f"-> {result.best_hyperparams_path} (table: {result.out / TABLE_FILE})"
    )
    return 0


def parse_tasks(text: str) -> list[str]:
    """A comma-separated subset of the task table's names and ``heldout``."""
    names = (*TASK_NAMES, HELDOUT_TASK)
    tasks = [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in tasks if t not in names]
    if bad or not tasks:
        raise ValueError(f"--tasks must be a comma-separated subset of {names}, got {text!r}")
    return tasks


def parse_algos(text: str) -> list[str]:
    """``--algos``: a comma-separated subset of the RL algorithms, in that order."""
    from agents.rl.hyperparams import ALGORITHMS as RL_ALGORITHMS

    algos = [a for a in text.split(",") if a]
    bad = sorted(set(algos) - set(RL_ALGORITHMS))
    if bad or not algos:
        raise ValueError(
            f"--algos must be a comma-separated subset of {RL_ALGORITHMS}, got {text!r}"
        )
    return algos


def cmd_leaderboard(args: argparse.Namespace) -> int:
    """Train missing RL runs if asked, rank every agent and print the rows."""
    from agents.experiments.leaderboard import train_missing_runs
    from soft_shape_envs.executors import make_executor

    tasks = parse_tasks(args.tasks)
    algos = parse_algos(args.algos)
    if args.timesteps and args.algo not in algos:
        raise ValueError(f"--algo {args.algo} trains runs that --algos {args.algos} leaves out")
    root = Path(args.rl_root)
    env_kwargs = _env_kwargs(args)
    executor = make_executor(args.executor, ray_address=args.ray_address)
    try:
        if args.timesteps:
            train_missing_runs(
                root,
                tasks,
                args.rl_seeds,
                args.timesteps,
                args.n_envs,
                env_kwargs,
                log=lambda line: print(line, file=sys.stderr),
                executor=executor,
                algo=args.algo,
                **_train_options(args, args.algo),
            )
        return _rank(args, tasks, algos, root, env_kwargs, executor)
    finally:
        executor.shutdown(cancel_futures=True)


def _rank(
    args: argparse.Namespace,
    tasks: list[str],
    algos: list[str],
    root: Path,
    env_kwargs: dict[str, Any],
    executor: Executor,
) -> int:
    from agents.experiments.leaderboard import run_leaderboard
    from agents.rl.run import rl_run_dirs

    rl_dirs = rl_run_dirs(root, algos, tasks)
    for algo, by_task in rl_dirs.items():
        missing = [task for task, dirs in by_task.items() if not dirs]
        if missing:
            print(
                f"note: no {algo} runs under {root / algo} for {', '.join(missing)} "
                f"(--algo {algo} --timesteps N trains them)",
                file=sys.stderr,
            )
    document = run_leaderboard(
        Path(args.out),
        [Path(m) for m in args.koopman_model] if args.koopman_model else None,
        rl_dirs,
        tasks=tasks,
        seeds=[args.seed + i for i in range(args.episodes)],
        env_kwargs=env_kwargs,
        adaptive=not args.no_adaptive,
        executor=executor,
        mpc_solver=mpc_solver(args),
    )
    for row in document["rows"]:
        print(
            f"{row['task']:>6} {row['agent']:<12} final error IQM "
            f"{row['final_error_m_iqm'] * 100:7.2f} cm [{row['final_error_m_ci_low'] * 100:.2f}, "
            f"{row['final_error_m_ci_high'] * 100:.2f}]  success {row['success_rate']:.2f}"
        )
    print(f"leaderboard -> {Path(args.out) / 'leaderboard.md'}")
    return 0


def _add_training_options(
    parser: argparse.ArgumentParser, n_envs: int = 1, run_files: bool = True
) -> None:
    """The options of a training run; ``run_files`` adds checkpointing and the bar."""
    parser.add_argument("--n-envs", type=int, default=n_envs, help="parallel envs (arms)")
    parser.add_argument(
        "--vector",
        choices=list(VECTOR_MODES),
        default="native",
        help="native: all arms in one PyElastica memory block (default); split: one such "
        "batched env per core; subproc: SubprocVecEnv of single envs",
    )
    parser.add_argument("--n-elements", type=int, help="rod elements (default 50)")
    parser.add_argument("--max-steps", type=int, help="episode length (default 300)")
    parser.add_argument(
        "--hyperparams",
        help="YAML keyed by task: a path or a shipped name such as ppo_native8 "
        "(default: the shipped <algo>.yml; tune: ppo_native8 for PPO at 8 arms, and a "
        "continued study's own searched.yml)",
    )
    parser.add_argument("--eval-freq", type=int, default=10_000, help="env steps between evals")
    if run_files:
        parser.add_argument("--checkpoint-freq", type=int, default=50_000, help="env steps")
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: Any) -> None:
    """Add train, train-ppo, tune and leaderboard to the ``softarm`` parser."""
    from agents.rl.hyperparams import ALGORITHMS

    for name, help_text in (
        ("train", "train an SB3 baseline (--algo ppo, sac or td3) on one task"),
        ("train-ppo", "train the SB3 PPO baseline on one task (softarm train --algo ppo)"),
    ):
        train = sub.add_parser(name, help=help_text)
        if name == "train":
            train.add_argument("--algo", choices=list(ALGORITHMS), default="ppo")
        train.add_argument("--target", choices=list(TASK_NAMES), default="tip")
        train.add_argument("--timesteps", type=int, required=True, help="env steps")
        train.add_argument("--seed", type=int, default=0)
        train.add_argument("--out", required=True, help="run folder")
        train.add_argument("--overwrite", action="store_true", help="replace a model in --out")
        train.add_argument(
            "--resume",
            action="store_true",
            help="continue the run in --out (final model or newest checkpoint, with its "
            "replay buffer for SAC and TD3) up to --timesteps",
        )
        _add_training_options(train)
        train.set_defaults(func=cmd_train)

    tuner = sub.add_parser(
        "tune", help="a small Optuna search over one algorithm's hyperparameters on one task"
    )
    tuner.add_argument("--algo", choices=list(ALGORITHMS), default="ppo")
    tuner.add_argument("--target", choices=list(TASK_NAMES), default="C")
    tuner.add_argument("--trials", type=int, default=8, help="finished trials in all")
    tuner.add_argument("--timesteps", type=int, required=True, help="env steps per trial")
    tuner.add_argument("--seed", type=int, default=0, help="training and sampler seed")
    tuner.add_argument(
        "--out", required=True, help="study folder (study.db, trials/, tuning.md, best.yml)"
    )
    _add_training_options(tuner, n_envs=8, run_files=False)
    tuner.set_defaults(func=cmd_tune)

    board = sub.add_parser("leaderboard", help="rank every registered agent on the tasks")
    board.add_argument("--out", default="results/leaderboard")
    board.add_argument(
        "--koopman-model",
        nargs="+",
        help="fitted Koopman model(s) (.npz), one row per lift; omit: no MPC rows",
    )
    board.add_argument(
        "--rl-root", default="runs", help="holds <algo>/<task>/seed_<s>/ RL run folders"
    )
    board.add_argument(
        "--algos",
        default="ppo,sac,td3",
        help="comma-separated RL agents to rank (those with runs get rows)",
    )
    board.add_argument(
        "--tasks",
        default=",".join(LEADERBOARD_TASKS),
        help="comma-separated; heldout: the 20 held-out targets of the goal task",
    )
    board.add_argument("--episodes", type=int, default=1, help="evaluation episodes per agent")
    board.add_argument("--seed", type=int, default=0, help="first evaluation reset seed")
    board.add_argument(
        "--timesteps", type=int, help="first train the missing --algo runs with this budget"
    )
    board.add_argument(
        "--algo",
        choices=list(ALGORITHMS),
        default="ppo",
        help="the algorithm --timesteps trains",
    )
    board.add_argument("--rl-seeds", type=int, default=5, help="training seeds per task")
    add_executor_options(board)
    add_mpc_solver_option(board)
    board.add_argument(
        "--no-adaptive",
        action="store_true",
        help="skip the adaptive Koopman-MPC rows (one per model file by default)",
    )
    _add_training_options(board)
    board.set_defaults(func=cmd_leaderboard)
