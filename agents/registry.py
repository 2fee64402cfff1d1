"""The agent registry: every agent the suite can evaluate, by name.

``softarm evaluate --agent NAME``, ``softarm leaderboard`` and ``softarm robustness``
(``--agent NAME[=SOURCE]``: which agents, their rows, order and colours) and anything
else that builds agents by name ask this table. A name that is not registered raises
``ValueError`` listing the registered ones. Adding an agent is one
:func:`register_agent` call with a factory, from any module (a plugin).

Every agent declares what it is built from (:attr:`AgentSpec.needs`):

- ``"nothing"``: a fixed baseline (``zero``, ``random``); one run per task, or one per
  action seed for a seeded one (``random``, :attr:`AgentSpec.seeded`).
- ``"model file"``: one file (a fitted Koopman model); ``SOURCE`` is that file.
- ``"run folder"``: a trained run (an SB3 run folder); ``SOURCE`` is one run folder, a
  folder of seeds ``seed_<n>/``, the agent's folder ``<task>/seed_<n>/`` or a root of
  several agents ``<name>/<task>/seed_<n>/`` (a labelled row ``NAME@LABEL``: its own
  ``NAME@LABEL/`` there, else ``NAME/``). :func:`find_runs` is the one function
  that resolves it, for the leaderboard and the robustness grid alike; a run is
  finished when it holds the agent's :attr:`AgentSpec.run_file`.

One agent may give several rows: ``NAME@LABEL`` (``--agent sac@600k=runs``) is the
registered agent ``NAME`` under a row of its own, for another training budget or
hyperparameter file beside the published row. A labelled name is accepted wherever a
name is; :func:`base_agent` gives its registered agent, whose spec, family and colour
it has.

Factories import their agent's package when called: looking a name up never imports
torch (RL baselines) or a QP solver (Koopman-MPC).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from agents.base import Predictor
from agents.rl.run import MODEL_FILE as RL_MODEL_FILE  # a finished SB3 run's file (no torch)
from soft_shape_envs.tasks import training_task

AgentNeeds = Literal["nothing", "model file", "run folder"]
AGENT_NEEDS: tuple[str, ...] = ("nothing", "model file", "run folder")
"""What an agent is built from: nothing (a fixed baseline), a model file, a run folder."""
AgentFamily = Literal["koopman", "rl", "distilled", "baseline", "other"]
AGENT_FAMILIES: tuple[str, ...] = ("koopman", "rl", "distilled", "baseline", "other")
"""The kinds of agent, in the board's order: Koopman-MPC, reinforcement learning, a
policy distilled from another agent, a fixed baseline, anything else (a plugin's
default). The rows, the probability-of-improvement pairs and the page's filter all use
:func:`agent_family`."""


@dataclass(frozen=True)
class AgentContext:
    """What a factory may use to build its agent.

    Attributes:
        source: the model file or run folder (agents that need one; None otherwise).
        max_torque_density: the env's action scale [N*m/m].
        seed: seed of a stochastic baseline.
        mpc_solver: the QP solver of an MPC agent (``--mpc-solver``; None: its default).
        observation_noise_std: the sensor model the experiment states, sigma [m] in
            the env's convention; an MPC agent's state estimator is told it
            (``MPCSettings.observation_noise_std``), other agents ignore it.
    """

    source: Path | None
    max_torque_density: float
    seed: int = 0
    mpc_solver: str | None = None
    observation_noise_std: float = 0.0


@dataclass(frozen=True)
class AgentSpec:
    """One registered agent.

    Attributes:
        name: the registry key (``--agent``, leaderboard rows).
        description: one line for ``--help``.
        factory: builds the predictor from an :class:`AgentContext`.
        needs: what the agent is built from (:data:`AGENT_NEEDS`): ``"nothing"``, a
            ``"model file"`` or a ``"run folder"`` (``None`` is read as ``"nothing"``).
        colour: its colour in the leaderboard's figures (a matplotlib colour).
        extra: the install extra its factory needs (``None``: the base install).
        run_file: for a run-folder agent, the file a finished run folder holds (a run
            without it is still training and is not ranked).
        variant_of: for an agent whose source picks a more specific registered agent
            (``koopman-mpc`` on a strain-lift model is ``koopman-mpc-strain``), the name
            of that agent given the source; None: the agent is itself.
        family: its kind (:data:`AGENT_FAMILIES`): ``"koopman"``, ``"rl"``,
            ``"distilled"`` (a policy learnt from another agent), ``"baseline"`` or
            ``"other"`` (the default, e.g. a plugin's agent).
        seeded: its actions are drawn from :attr:`AgentContext.seed` (a stochastic
            baseline such as ``random``): the leaderboard runs it once per action seed,
            each seed a run of its row, as an RL row's runs are its training seeds.
    """

    name: str
    description: str
    factory: Callable[[AgentContext], Predictor]
    needs: AgentNeeds
    colour: str
    extra: str | None = None
    run_file: str = "run.json"
    variant_of: Callable[[Path], str] | None = None
    family: AgentFamily = "other"
    seeded: bool = False

    def __post_init__(self) -> None:
        if self.needs is None:
            object.__setattr__(self, "needs", "nothing")
        if self.needs not in AGENT_NEEDS:
            raise ValueError(
                f"agent {self.name!r}: needs must be one of {AGENT_NEEDS}, got {self.needs!r}"
            )
        if self.seeded and self.needs != "nothing":
            raise ValueError(
                f"agent {self.name!r}: only an agent that needs nothing is seeded (its runs "
                f"are its action seeds); a {self.needs} agent's runs are its sources"
            )
        if self.family not in AGENT_FAMILIES:
            raise ValueError(
                f"agent {self.name!r}: family must be one of {AGENT_FAMILIES}, got {self.family!r}"
            )

    @property
    def source(self) -> str | None:
        """What the agent is loaded from, None for nothing (the former field)."""
        return None if self.needs == "nothing" else self.needs


AGENTS: dict[str, AgentSpec] = {}
"""Registered agents by name; the leaderboard lists them in this order."""


def register_agent(spec: AgentSpec) -> AgentSpec:
    """Add ``spec`` to :data:`AGENTS` (``ValueError`` if the name is taken)."""
    if spec.name in AGENTS:
        raise ValueError(f"agent {spec.name!r} is already registered")
    AGENTS[spec.name] = spec
    return spec


LABEL_SEPARATOR = "@"
"""``NAME@LABEL``: the registered agent ``NAME`` in a row of its own (module docstring)."""
_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def base_agent(name: str) -> str:
    """The registered agent of a row name: ``NAME`` of ``NAME@LABEL``, else ``name``.

    Raises:
        ValueError: the label is empty or holds other characters than letters,
            digits, ``.``, ``_`` and ``-``.
    """
    base, sep, label = name.partition(LABEL_SEPARATOR)
    if sep and not _LABEL.fullmatch(label):
        raise ValueError(
            f"agent {name!r}: the label after {LABEL_SEPARATOR!r} must be letters, digits, "
            f"'.', '_' or '-' (e.g. {base}{LABEL_SEPARATOR}600k), got {label!r}"
        )
    return base


def agent_label(name: str) -> str | None:
    """The ``LABEL`` of a row name ``NAME@LABEL`` (None for a plain name)."""
    base_agent(name)
    _, sep, label = name.partition(LABEL_SEPARATOR)
    return label if sep else None


def registered_spec(name: str) -> AgentSpec | None:
    """The spec of a row name's agent (``NAME`` of ``NAME@LABEL``), None where it is not
    registered (e.g. a row of an older board file whose plugin is not installed)."""
    return AGENTS.get(name.partition(LABEL_SEPARATOR)[0])


def agent_family(name: str) -> str:
    """The family (:data:`AGENT_FAMILIES`) of the agent ``name``: its registered
    ``family``, ``"other"`` for a name not registered (:func:`registered_spec`). The
    one notion of family: the board's rows, its probability-of-improvement pairs and
    the page's filter all read it."""
    spec = registered_spec(name)
    return "other" if spec is None else spec.family


def get_agent_spec(name: str) -> AgentSpec:
    """The registered agent ``name``, or ``NAME``'s for ``NAME@LABEL`` (``ValueError``
    listing the registered ones)."""
    try:
        return AGENTS[base_agent(name)]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; registered: {', '.join(AGENTS)}") from None


def make_agent(
    name: str,
    source: Path | str | None = None,
    max_torque_density: float = 1000.0,
    seed: int = 0,
    mpc_solver: str | None = None,
    observation_noise_std: float = 0.0,
) -> Predictor:
    """Build the registered agent ``name`` for an env of action scale ``max_torque_density``
    (an MPC agent with the QP solver ``mpc_solver`` when given, and told the sensor
    model ``observation_noise_std`` [m] for its state estimator).

    Raises:
        ValueError: ``name`` is not registered, or it needs a ``source`` and got none.
    """
    spec = get_agent_spec(name)
    if spec.needs != "nothing" and source is None:
        raise ValueError(f"agent {name!r} needs a {spec.needs} (--model)")
    context = AgentContext(
        source=None if source is None else Path(source),
        max_torque_density=float(max_torque_density),
        seed=seed,
        mpc_solver=mpc_solver,
        observation_noise_std=float(observation_noise_std),
    )
    return spec.factory(context)


@dataclass(frozen=True)
class AgentChoice:
    """An agent chosen for a leaderboard or a robustness grid: ``--agent NAME[=SOURCE]``.

    Attributes:
        name: a registered agent, or ``NAME@LABEL`` for a row of its own.
        source: its model file or run folder(s) (see the module docstring); None for an
            agent that needs nothing.
    """

    name: str
    source: Path | None = None

    @classmethod
    def parse(cls, text: str) -> AgentChoice:
        """``NAME[@LABEL]`` or ``NAME[@LABEL]=SOURCE`` (``ValueError`` for an
        unregistered name or a bad label)."""
        name, sep, source = text.partition("=")
        get_agent_spec(name.strip())
        if sep and not source.strip():
            raise ValueError(f"--agent {text!r}: SOURCE after '=' is empty")
        return cls(name.strip(), Path(source.strip()) if sep else None)

    def resolved(self) -> AgentChoice:
        """The same choice under the name of the variant its source picks
        (:attr:`AgentSpec.variant_of`)."""
        spec = get_agent_spec(self.name)
        if spec.variant_of is None or self.source is None:
            return self
        label = agent_label(self.name)
        variant = spec.variant_of(self.source)
        return AgentChoice(variant if label is None else f"{variant}@{label}", self.source)

    def check(self) -> AgentSpec:
        """The agent's spec, once its source fits what it needs.

        Raises:
            ValueError: a model-file or run-folder agent without a source, or a source
                for an agent that needs nothing.
            FileNotFoundError: the source does not exist.
        """
        spec = get_agent_spec(self.name)
        if spec.needs == "nothing":
            if self.source is not None:
                raise ValueError(f"agent {self.name!r} needs nothing, got {self.source}")
            return spec
        if self.source is None:
            raise ValueError(f"agent {self.name!r} needs a {spec.needs}: --agent {self.name}=PATH")
        if not self.source.exists():
            raise FileNotFoundError(f"agent {self.name!r}: no such {spec.needs} {self.source}")
        return spec


def koopman_choices(models: Sequence[Path | str], adaptive: bool = True) -> list[AgentChoice]:
    """Each model file's Koopman-MPC and (``adaptive``) its adaptive variant; each is
    ranked as its lift's agent (:meth:`AgentChoice.resolved`)."""
    names = ("koopman-mpc", "koopman-mpc-adaptive") if adaptive else ("koopman-mpc",)
    return [AgentChoice(name, Path(model)) for model in models for name in names]


def default_choices(
    models: Sequence[Path | str] = (),
    rl_root: Path | str | None = None,
    adaptive: bool = True,
) -> list[AgentChoice]:
    """The agents ranked when none is chosen: each model file's Koopman-MPC (and its
    adaptive variant), every registered run-folder agent with its runs under
    ``rl_root`` (``<rl_root>/<name>/<task>/seed_<n>/``) and each labelled row there
    (``<rl_root>/<name>@<label>/``), and every registered agent that needs nothing, in
    registry order within each group."""
    choices = koopman_choices(models, adaptive)
    if rl_root is not None:
        root = Path(rl_root)
        for spec in AGENTS.values():
            if spec.needs == "run folder":
                labelled = sorted(p.name for p in root.glob(f"{spec.name}@*") if p.is_dir())
                choices += [AgentChoice(name, root) for name in [spec.name, *labelled]]
    return choices + [AgentChoice(s.name) for s in AGENTS.values() if s.needs == "nothing"]


def run_seed(folder: Path | str) -> int | None:
    """The training seed of a run folder named ``seed_<n>`` (None for another name)."""
    suffix = Path(folder).name.removeprefix("seed_")
    return int(suffix) if Path(folder).name.startswith("seed_") and suffix.isdigit() else None


def runs_root(source: Path | str, name: str) -> Path:
    """The folder of agent ``name``'s runs: ``source/name`` when ``source`` is a root of
    several agents' runs (a labelled row's ``source/NAME@LABEL``, else its agent's
    ``source/NAME``), else ``source`` itself."""
    source = Path(source)
    for folder in dict.fromkeys((name, base_agent(name))):
        if (source / folder).is_dir():
            return source / folder
    return source


def find_runs(
    source: Path | str, name: str, task: str, seeds: Sequence[int] | None = None
) -> list[Path]:
    """The finished run folders of the run-folder agent ``name`` on ``task``, by seed.

    The convention is ``<root>/<name>/<task>/seed_<n>/``, a held-out task's runs being
    its training task's (:func:`soft_shape_envs.tasks.training_task`). ``source`` may be
    the root, the agent's folder (``<task>/seed_<n>/``), a folder of one task's seeds
    (``seed_<n>/``) or one run folder. A run is finished when it holds the agent's
    :attr:`AgentSpec.run_file`.

    Args:
        source: where the runs are (see above).
        name: a registered run-folder agent.
        task: the task whose runs are wanted.
        seeds: keep these training seeds only (None: every seed).

    Returns:
        The run folders, sorted by seed ([] where the task has none).
    """
    spec = get_agent_spec(name)
    if spec.needs != "run folder":
        raise ValueError(f"agent {name!r} is not a run-folder agent (it needs {spec.needs})")
    base = runs_root(source, name)
    if (base / spec.run_file).is_file():  # one run folder
        found = [base]
    else:
        seeds_folder = base if any(base.glob("seed_*")) else base / training_task(task)
        found = [d for d in seeds_folder.glob("seed_*") if (d / spec.run_file).is_file()]
    if seeds is not None:
        found = [d for d in found if run_seed(d) in seeds]

    def order(path: Path) -> tuple[int, str]:
        seed = run_seed(path)
        return (seed, "") if seed is not None else (1 << 30, path.name)

    return sorted(found, key=order)


def _koopman_mpc(lift: str | None, adaptive: bool = False) -> Callable[[AgentContext], Predictor]:
    def build(context: AgentContext) -> Predictor:
        from agents.koopman.lifts import lift_of
        from agents.mpc.agent import load_agent

        assert context.source is not None
        solver = {} if context.mpc_solver is None else {"solver": context.mpc_solver}
        agent = load_agent(
            context.source,
            adaptive=adaptive,
            max_torque_density=context.max_torque_density,
            observation_noise_std=context.observation_noise_std,
            **solver,
        )
        found = lift_of(agent.model).name
        if lift is not None and found != lift:
            raise ValueError(f"{context.source}: a {found!r}-lift model, not a {lift!r}-lift one")
        return agent

    return build


def _koopman_variant(adaptive: bool) -> Callable[[Path], str]:
    def name(source: Path) -> str:
        from agents.koopman.edmd import KoopmanModel
        from agents.koopman.lifts import lift_of

        return lift_of(KoopmanModel.load(source)).registry_name(adaptive)

    return name


def _rl_run(context: AgentContext) -> Predictor:
    """An SB3 run folder (PPO, SAC or TD3: its run.json names the algorithm)."""
    from agents.rl.agent import RLAgent

    assert context.source is not None
    return RLAgent.load(context.source)


def _distilled(context: AgentContext) -> Predictor:
    """A student file of ``softarm distill`` (numpy inference, no torch)."""
    from agents.imitation import DistilledAgent

    assert context.source is not None
    return DistilledAgent.load(context.source)


def _zero(context: AgentContext) -> Predictor:
    from agents.evaluation import ConstantAgent

    return ConstantAgent(np.zeros(10, np.float32))


def _random(context: AgentContext) -> Predictor:
    from agents.evaluation import RandomActionAgent

    return RandomActionAgent(context.seed)


register_agent(
    AgentSpec(
        "koopman-mpc",
        "Koopman-MPC on a fitted model file (the variant its lift registers)",
        _koopman_mpc(None),
        "model file",
        "tab:blue",
        "mpc",
        variant_of=_koopman_variant(adaptive=False),
        family="koopman",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-strain",
        "Koopman-MPC tracking strains (a strain-lift model file)",
        _koopman_mpc("strain"),
        "model file",
        "tab:green",
        "mpc",
        family="koopman",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-adaptive",
        "Koopman-MPC whose model keeps learning online (recursive least squares), any lift",
        _koopman_mpc(None, adaptive=True),
        "model file",
        "tab:cyan",
        "mpc",
        variant_of=_koopman_variant(adaptive=True),
        family="koopman",
    )
)
register_agent(
    AgentSpec(
        "koopman-mpc-strain-adaptive",
        "the strain-lift Koopman-MPC whose model keeps learning online",
        _koopman_mpc("strain", adaptive=True),
        "model file",
        "tab:olive",
        "mpc",
        family="koopman",
    )
)


def _koopman_mpc_fast(context: AgentContext) -> Predictor:
    from agents.mpc.feedforward import fast_tip_agent

    assert context.source is not None
    return fast_tip_agent(
        context.source,
        context.max_torque_density,
        context.mpc_solver,
        observation_noise_std=context.observation_noise_std,
    )


register_agent(
    AgentSpec(
        "koopman-mpc-strain-fast",
        "on the paper's tip target, the adaptive strain MPC's recorded trajectory (published "
        "model) to 2.5 s, then that MPC at input-rate weight 1.0 (elsewhere: that MPC)",
        _koopman_mpc_fast,
        "model file",
        "darkgoldenrod",
        "mpc",
        family="koopman",
    )
)
register_agent(
    AgentSpec(
        "ppo",
        "a trained SB3 PPO run folder (softarm train --algo ppo)",
        _rl_run,
        "run folder",
        "tab:orange",
        "rl",
        run_file=RL_MODEL_FILE,
        family="rl",
    )
)
register_agent(
    AgentSpec(
        "sac",
        "a trained SB3 SAC run folder (softarm train --algo sac)",
        _rl_run,
        "run folder",
        "tab:purple",
        "rl",
        run_file=RL_MODEL_FILE,
        family="rl",
    )
)
register_agent(
    AgentSpec(
        "td3",
        "a trained SB3 TD3 run folder (softarm train --algo td3)",
        _rl_run,
        "run folder",
        "tab:brown",
        "rl",
        run_file=RL_MODEL_FILE,
        family="rl",
    )
)
register_agent(
    AgentSpec(
        "distilled",
        "an MLP distilled from an expert controller by DAgger (softarm distill)",
        _distilled,
        "model file",
        "tab:pink",
        family="distilled",
    )
)
register_agent(
    AgentSpec(
        "zero",
        "zero action: the arm stays straight",
        _zero,
        "nothing",
        "tab:gray",
        family="baseline",
    )
)
register_agent(
    AgentSpec(
        "random",
        "uniform random actions (seeded)",
        _random,
        "nothing",
        "tab:red",
        family="baseline",
        seeded=True,
    )
)
