"""``softarm`` subcommands of the RL baselines: train (train-ppo), tune and leaderboard,
and board-page (the leaderboard's HTML page rebuilt from its JSON).

torch and SB3 are imported inside the commands, so ``softarm --help`` stays instant
and works without the ``[rl]`` extra. RL run folders live at
``RL_ROOT/<algo>/<task>/seed_<seed>/`` (what ``softarm leaderboard`` looks for and where
it trains missing runs).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from agents.cli.choices import add_action_seeds_option, add_agent_options, parse_tasks
from agents.cli.env import add_executor_options
from agents.cli.model import add_mpc_solver_option, mpc_solver
from agents.registry import AgentChoice
from agents.rl.run import VECTOR_MODES
from soft_shape_envs.tasks import leaderboard_task_names, task_names


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    if args.n_elements:
        kwargs["n_elements"] = args.n_elements
    if args.max_steps:
        kwargs["max_episode_steps"] = args.max_steps
    return kwargs


def hyperparams_arguments(items: Sequence[str] | None) -> dict[str, Any]:
    """``--hyperparams [FILE] [KEY=VALUE ...]`` as ``train_rl`` / ``tune`` arguments: the
    file (a path or a shipped name; None: the command's default) and RL Zoo-style
    overrides, read as RL Zoo reads them (``KEY:VALUE`` works too)."""
    from agents.rl.hyperparams import resolve_hyperparams
    from agents.rl.zoo import parse_overrides

    items = list(items or [])
    files = [i for i in items if Path(i).is_file() or not _OVERRIDE.match(i)]
    if len(files) > 1:
        raise ValueError(f"--hyperparams takes one file and KEY=VALUE overrides, got {files}")
    overrides = parse_overrides([i for i in items if i not in files])
    return {
        "hyperparams_path": resolve_hyperparams(files[0]) if files else None,
        "hyperparams": overrides or None,
    }


_OVERRIDE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*[=:]")


def _train_options(args: argparse.Namespace, algo: str = "ppo") -> dict[str, Any]:
    """``train_rl`` options from the parsed training options (``algo``: kept for the
    callers' signature; the default file is ``train_rl``'s own)."""
    del algo
    return {
        **hyperparams_arguments(args.hyperparams),
        "progress_bar": not args.no_progress,
        "eval_freq": args.eval_freq,
        "checkpoint_freq": args.checkpoint_freq,
        "vector": args.vector,
    }


def cmd_train(args: argparse.Namespace) -> int:
    """Train (or resume) one SB3 run (PPO, SAC or TD3) and print its final evaluation."""
    from agents.rl.run import read_run
    from agents.rl.training import train_rl

    algo = args.algo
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
    from agents.experiments.tuning import TABLE_FILE, tune
    from soft_shape_envs.executors import progress_bar_callback

    chosen = hyperparams_arguments(args.hyperparams)
    result = tune(
        args.algo,
        args.target,
        Path(args.out),
        n_trials=args.trials,
        timesteps=args.timesteps,
        seed=args.seed,
        n_envs=args.n_envs,
        hyperparams_path=chosen["hyperparams_path"],
        overrides=chosen["hyperparams"],
        env_kwargs=_env_kwargs(args),
        eval_freq=args.eval_freq,
        vector=args.vector,
        progress=progress_bar_callback(f"tune {args.algo} {args.target}: trials"),
    )
    if result.best is None:
        print(f"no trial completed -> {result.out}")
        return 1
    print(
        f"best trial {result.best['number']}: {100 * result.best['score_m']:.2f} cm "
        f"-> {result.best_hyperparams_path} (table: {result.out / TABLE_FILE})"
    )
    return 0


def cmd_leaderboard(args: argparse.Namespace) -> int:
    """Train missing RL runs if asked, rank the chosen agents and print the rows."""
    from agents.cli.choices import agent_choices
    from agents.experiments.leaderboard import train_missing_runs
    from soft_shape_envs.executors import make_executor

    tasks = parse_tasks(args.tasks)
    mpc_solver(args)  # an unknown solver name fails before anything else is checked
    choices = agent_choices(args)
    if args.timesteps and args.algo not in {choice.name for choice in choices}:
        raise ValueError(f"--algo {args.algo} trains runs that the chosen agents leave out")
    env_kwargs = _env_kwargs(args)
    executor = make_executor(args.executor, ray_address=args.ray_address)
    try:
        if args.timesteps:
            train_missing_runs(
                Path(args.rl_root),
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
        identification = None
        if args.ident_seeds:
            from agents.experiments.identification_seeds import identification_choices

            fitted, identification = identification_choices(
                args.ident_root,
                args.ident_seeds,
                env_kwargs,
                adaptive=not args.no_adaptive,
                executor=executor,
                progress=not args.no_progress,
            )
            choices = [*fitted, *choices]
        return _rank(args, tasks, choices, env_kwargs, executor, identification)
    finally:
        executor.shutdown(cancel_futures=True)


def _rank(
    args: argparse.Namespace,
    tasks: list[str],
    choices: list[AgentChoice],
    env_kwargs: dict[str, Any],
    executor: Executor,
    identification: dict[str, Any] | None = None,
) -> int:
    from agents.experiments.leaderboard import plan_board, run_leaderboard

    plan = plan_board(choices, tasks, args.run_seeds)
    for choice in choices:
        missing = [task for task in tasks if all(e.name != choice.name for e in plan[task])]
        if missing and choice.source is not None and Path(choice.source).is_dir():
            print(
                f"note: no {choice.name} runs under {choice.source} for {', '.join(missing)} "
                f"(--algo {choice.name} --timesteps N trains them)",
                file=sys.stderr,
            )
    document = run_leaderboard(
        Path(args.out),
        choices,
        tasks=tasks,
        seeds=[args.seed + i for i in range(args.episodes)],
        env_kwargs=env_kwargs,
        executor=executor,
        run_seeds=args.run_seeds,
        action_seeds=range(args.action_seeds),
        progress=not args.no_progress,
        mpc_solver=mpc_solver(args),
        results=[Path(folder) for folder in args.results],
        robustness=args.robustness,
        identification=identification,
    )
    for row in document["rows"]:
        print(
            f"{row['task']:>6} {row['agent']:<12} final error IQM "
            f"{row['final_error_m_iqm'] * 100:7.2f} cm [{row['final_error_m_ci_low'] * 100:.2f}, "
            f"{row['final_error_m_ci_high'] * 100:.2f}]  success {row['success_rate']:.2f}"
        )
    print(f"leaderboard -> {Path(args.out) / 'leaderboard.md'}")
    print(f"page -> {Path(args.out) / 'leaderboard.html'}")
    return 0


def cmd_board_page(args: argparse.Namespace) -> int:
    """Rebuild the leaderboard page from its JSON (and a robustness grid's), optionally
    with a headless-Chromium screenshot of it."""
    from agents.experiments.board_page import read_page_input, screenshot_page, write_board_page
    from agents.experiments.leaderboard import LEADERBOARD_FORMAT
    from agents.experiments.robustness import ROBUSTNESS_FORMAT

    board = read_page_input(args.json, LEADERBOARD_FORMAT)
    grid = None if args.robustness is None else read_page_input(args.robustness, ROBUSTNESS_FORMAT)
    out = Path(args.out) if args.out else Path(args.json).with_suffix(".html")
    page = write_board_page(out, board, grid, embed_figures=args.embed_figures)
    print(f"page -> {page}")
    if args.screenshot:
        width, height = args.window
        shot = screenshot_page(page, args.screenshot, width, height, fragment=args.view)
        print(f"screenshot -> {shot}")
    return 0


def window_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels, e.g. ``1600x2400``."""
    width, _, height = text.lower().partition("x")
    if not (width.isdigit() and height.isdigit() and int(width) > 0 and int(height) > 0):
        raise argparse.ArgumentTypeError(f"window size must be WIDTHxHEIGHT, got {text!r}")
    return int(width), int(height)


def _add_training_options(
    parser: argparse.ArgumentParser, n_envs: int | None = 1, run_files: bool = True
) -> None:
    """The options of a training run; ``run_files`` adds checkpointing and the bar."""
    parser.add_argument(
        "--n-envs",
        type=int,
        default=n_envs,
        help="parallel envs (arms)" + ("" if n_envs else "; default: the file's n_envs, else 1"),
    )
    parser.add_argument(
        "--vector",
        choices=list(VECTOR_MODES),
        default="native",
        help="native: all arms in one PyElastica memory block, its physics on one thread "
        "per 4 arms up to every core (default); split: one such batched env per core, one "
        "physics thread each; subproc: SubprocVecEnv of single envs",
    )
    parser.add_argument("--n-elements", type=int, help="rod elements (default 50)")
    parser.add_argument("--max-steps", type=int, help="episode length (default 300)")
    parser.add_argument(
        "--hyperparams",
        nargs="+",
        metavar="FILE|KEY=VALUE",
        help="an RL Zoo hyperparameter file (a path or a shipped name such as ppo_native8; "
        "default: the shipped <algo>.yml; tune: ppo_native8 for PPO at 8 arms, and a "
        "continued study's own searched.yml) and/or RL Zoo-style overrides of its "
        "task entry, e.g. learning_rate=lin_3.0e-4 'policy_kwargs=dict(net_arch=[64, 64])'",
    )
    parser.add_argument("--eval-freq", type=int, default=10_000, help="env steps between evals")
    if run_files:
        parser.add_argument("--checkpoint-freq", type=int, default=50_000, help="env steps")
        parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_train_commands(sub: Any, algorithms: Sequence[str]) -> None:
    """``train`` and its PPO shorthand ``train-ppo``."""
    for name, help_text in (
        ("train", "train an SB3 baseline (--algo ppo, sac or td3) on one task"),
        ("train-ppo", "train the SB3 PPO baseline on one task (softarm train --algo ppo)"),
    ):
        train = sub.add_parser(name, help=help_text)
        if name == "train":
            train.add_argument("--algo", choices=list(algorithms), default="ppo")
        else:
            train.set_defaults(algo="ppo")
        train.add_argument("--target", choices=list(task_names()), default="tip")
        train.add_argument(
            "--timesteps", type=int, help="env steps (default: the file's n_timesteps)"
        )
        train.add_argument("--seed", type=int, default=0)
        train.add_argument("--out", required=True, help="run folder")
        train.add_argument("--overwrite", action="store_true", help="replace a model in --out")
        train.add_argument(
            "--resume",
            action="store_true",
            help="continue the run in --out (final model or newest checkpoint, with its "
            "replay buffer for SAC and TD3) up to --timesteps",
        )
        _add_training_options(train, n_envs=None)
        train.set_defaults(func=cmd_train)


def cmd_export_policy(args: argparse.Namespace) -> int:
    """Export complete RL run folders without their training state and print the sizes."""
    from agents.rl.export import export_run

    if len(args.runs) > 1 and args.root is None:
        raise ValueError("several runs need --root (their paths below it are kept)")
    for run in map(Path, args.runs):
        out = (
            Path(args.out) / run.resolve().relative_to(Path(args.root).resolve())
            if args.root
            else Path(args.out)
        )
        export_run(run, out, overwrite=args.overwrite, env_steps=args.env_steps)
        size = sum(path.stat().st_size for path in out.iterdir() if path.is_file())
        print(f"{run} -> {out} ({size / 1e6:.2f} MB)")
    return 0


def _add_export_command(sub: Any) -> None:
    export = sub.add_parser(
        "export-policy",
        help="publish RL runs: policy and normalisation without optimizer state or replay buffer",
    )
    export.add_argument("runs", nargs="+", help="complete run folders (softarm train --out)")
    export.add_argument(
        "--out", required=True, help="the exported run folder (or tree, with --root)"
    )
    export.add_argument(
        "--root",
        help="keep each run's path below ROOT under --out (runs/ppo/C/seed_0 -> OUT/ppo/C/seed_0)",
    )
    export.add_argument("--overwrite", action="store_true", help="replace an earlier export")
    export.add_argument(
        "--env-steps",
        type=int,
        help="export the checkpoint after N env steps as the run of an N-step budget "
        "(a 600k SAC run's 300k checkpoint is its 300k row)",
    )
    export.set_defaults(func=cmd_export_policy)


def register(sub: Any) -> None:
    """Add train, train-ppo, tune, leaderboard and export-policy to the ``softarm`` parser."""
    from agents.rl.hyperparams import ALGORITHMS

    _add_train_commands(sub, ALGORITHMS)
    _add_export_command(sub)

    tuner = sub.add_parser(
        "tune", help="a small Optuna search over one algorithm's hyperparameters on one task"
    )
    tuner.add_argument("--algo", choices=list(ALGORITHMS), default="ppo")
    tuner.add_argument("--target", choices=list(task_names()), default="C")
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
    add_agent_options(board, rl_root="runs")
    board.add_argument(
        "--tasks",
        default=",".join(leaderboard_task_names()),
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
    add_action_seeds_option(board)
    board.add_argument(
        "--results",
        nargs="+",
        default=[],
        metavar="DIR",
        help="folders of submitted result files (softarm evaluate --benchmark), each "
        "checked against this board's protocol and ranked beside its rows "
        "(docs/protocol.md)",
    )
    board.add_argument(
        "--ident-seeds",
        nargs="+",
        type=int,
        default=[],
        metavar="SEED",
        help="identification seeds: each Koopman lift fitted on data collected with each "
        "seed (the README's protocols; seed 0 is the published data), each model one run "
        "of its Koopman-MPC rows; collected and fitted into --ident-root unless cached",
    )
    board.add_argument(
        "--ident-root",
        default="ident",
        help="cache of --ident-seeds: DIR/data/s<seed>/<dataset>/ and "
        "DIR/models/{koopman,strain}_s<seed>.npz (default ident)",
    )
    add_executor_options(board)
    add_mpc_solver_option(board)
    board.add_argument(
        "--robustness",
        metavar="JSON",
        help="a robustness grid's robustness.json, shown under the board in leaderboard.html",
    )
    _add_training_options(board)
    board.set_defaults(func=cmd_leaderboard)

    page = sub.add_parser(
        "board-page",
        help="rebuild the leaderboard page (leaderboard.html) from an existing leaderboard.json",
    )
    page.add_argument("json", help="a leaderboard.json; its folder's PNGs are the figures")
    page.add_argument("--robustness", metavar="JSON", help="a robustness grid's robustness.json")
    page.add_argument("--out", help="the page (default: the JSON's path with .html)")
    page.add_argument(
        "--embed-figures", action="store_true", help="put the figures into the page (base64)"
    )
    page.add_argument(
        "--screenshot", metavar="PNG", help="also screenshot the page (headless Chromium)"
    )
    page.add_argument(
        "--window",
        type=window_size,
        default=(1600, 2400),
        metavar="WxH",
        help="the screenshot's size in pixels (default 1600x2400)",
    )
    page.add_argument(
        "--view",
        default="",
        metavar="FRAGMENT",
        help="the screenshot's view as the page's URL fragment, e.g. task=C&sort=runs&open=C:ppo",
    )
    page.set_defaults(func=cmd_board_page)
