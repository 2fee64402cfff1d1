"""The docs' generator: Markdown written from the code and the committed ``results/`` files.

A page asks for generated content with a macro, ``{{ name(arguments) }}``, whose
arguments are Python literals: ``{{ tasks_table() }}``, ``{{ value("results/
reproduce.json", "tip_hold[agent=koopman-mpc-strain-adaptive].final_error_m", scale=100,
fmt=".2f") }}``. :func:`expand` replaces every macro of a page (the MkDocs hook
``docs/gen/hooks.py`` calls it at build time); an unknown macro, a missing file or a
path that selects nothing raises :class:`MacroError`, which fails the build. So a
number in the site's prose is read from its results file at every build and cannot
drift from it, and the tables of tasks, arguments, spaces and registries are read from
the code.

Paths into a JSON document are dot-separated keys; ``key[3]`` indexes a list,
``key[field=value,other=value]`` picks the elements of a list of objects whose fields
have those values, and ``key[*]`` takes every element; :func:`value` needs the path to
select one value, :func:`value_range` takes any number.
"""

from __future__ import annotations

import ast
import inspect
import json
import re
import subprocess
import sys
import tempfile
import textwrap
from collections.abc import Callable
from dataclasses import MISSING, fields
from functools import cache
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
"""The repository: results paths are relative to it, and its packages are the ones read."""
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
MACRO = re.compile(r"\{\{\s*([a-z_]+)\((.*?)\)\s*\}\}", re.DOTALL)
MACROS: dict[str, Callable[..., str]] = {}
"""The macros a page may call, by name."""


class MacroError(ValueError):
    """A macro that cannot be expanded: unknown, bad arguments, or data not found."""


def macro(function: Callable[..., str]) -> Callable[..., str]:
    """Register ``function`` as the macro of its name."""
    MACROS[function.__name__] = function
    return function


def expand(markdown: str, page: str = "?") -> str:
    """``markdown`` with every ``{{ macro(...) }}`` replaced by what it generates.

    Raises:
        MacroError: naming the page and the macro.
    """

    def replace(match: re.Match[str]) -> str:
        name, arguments = match.group(1), match.group(2)
        if name not in MACROS:
            raise MacroError(f"{page}: unknown macro {name!r}; macros: {sorted(MACROS)}")
        try:
            call = ast.parse(f"f({arguments})", mode="eval").body
            assert isinstance(call, ast.Call)
            args = [ast.literal_eval(a) for a in call.args]
            kwargs = {k.arg: ast.literal_eval(k.value) for k in call.keywords if k.arg}
            return MACROS[name](*args, **kwargs)
        except MacroError as error:
            raise MacroError(f"{page}: {{{{ {name}({arguments}) }}}}: {error}") from None
        except (ValueError, TypeError, KeyError, IndexError, SyntaxError) as error:
            raise MacroError(
                f"{page}: {{{{ {name}({arguments}) }}}}: {type(error).__name__}: {error}"
            ) from error

    return MACRO.sub(replace, markdown)


# -- results files --------------------------------------------------------------------


def results_path(path: str) -> Path:
    """``path`` (relative to the repository) if it exists, else ``MacroError``."""
    full = ROOT / path
    if not full.is_file():
        raise MacroError(f"no file {path}")
    return full


@cache
def load_json(path: str) -> Any:
    """The JSON document at ``path`` (relative to the repository), read once per build."""
    return json.loads(results_path(path).read_text(encoding="utf-8"))


_SEGMENT = re.compile(r"([^.\[\]]+)((?:\[[^\]]*\])*)")


def select(document: Any, path: str) -> list[Any]:
    """Every value of ``document`` that ``path`` selects (one unless ``[*]`` is used)."""
    values = [document]
    for key, brackets in _SEGMENT.findall(path):
        values = [v[key] if isinstance(v, dict) else _missing(key, v) for v in values]
        for selector in re.findall(r"\[([^\]]*)\]", brackets):
            values = [picked for v in values for picked in _pick(v, selector)]
    return values


def _missing(key: str, value: Any) -> Any:
    raise MacroError(f"{key!r} looked up in a {type(value).__name__}, not an object")


def _pick(values: Any, selector: str) -> list[Any]:
    if not isinstance(values, list):
        raise MacroError(f"[{selector}] applied to a {type(values).__name__}, not a list")
    if selector == "*":
        return list(values)
    if "=" not in selector:
        return [values[int(selector)]]
    wanted = dict(part.split("=", 1) for part in selector.split(","))
    found = [
        v
        for v in values
        if isinstance(v, dict) and all(str(v.get(k)) == w for k, w in wanted.items())
    ]
    if not found:
        raise MacroError(f"[{selector}] matches no element")
    return found


def _format(number: Any, scale: float, fmt: str) -> str:
    if number is None:
        return "never"
    scaled = float(number) * scale
    return format(round(scaled) if fmt.endswith("d") else scaled, fmt)


@macro
def value(path: str, key: str, scale: float = 1.0, fmt: str = "g", unit: str = "") -> str:
    """One number of a results file, times ``scale``, formatted (``fmt``) and with ``unit``."""
    found = select(load_json(path), key)
    if len(found) != 1:
        raise MacroError(f"{key} selects {len(found)} values in {path}, not 1")
    return _format(found[0], scale, fmt) + unit


@macro
def value_range(
    path: str, key: str, scale: float = 1.0, fmt: str = "g", unit: str = "", skip_none: bool = True
) -> str:
    """``min-max`` of the numbers ``key`` selects (with ``[*]``), formatted like :func:`value`."""
    numbers = [v for v in select(load_json(path), key) if v is not None or not skip_none]
    if not numbers:
        raise MacroError(f"{key} selects no number in {path}")
    low, high = _format(min(numbers), scale, fmt), _format(max(numbers), scale, fmt)
    return (low if low == high else f"{low}-{high}") + unit


def committed_at(path: str) -> str:
    """The short hash of the last commit that changed ``path`` (``uncommitted`` if none)."""
    result = subprocess.run(
        ["git", "log", "-1", "--format=%h", "--", path],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    return result.stdout.strip() or "uncommitted"


@macro
def provenance(path: str, command: str = "") -> str:
    """One line naming the results file, the command and commit that made it, and the
    commit that last changed the file."""
    made = ""
    if path.endswith(".json"):
        document = load_json(path)
        commit = document.get("commit") if isinstance(document, dict) else None
        command = command or (document.get("generated_by", "") if commit else command)
        made = f" at commit `{commit}`" if commit else ""
    else:
        results_path(path)
    by = f", made by `{command}`{made}" if command else made
    return f"*From `{path}`{by}; committed in `{committed_at(path)}`.*"


@macro
def include(path: str, drop_title: bool = True, shift: int = 1) -> str:
    """A generated Markdown file of ``results/`` (a tool's report), its headings moved
    ``shift`` levels down, its first ``#`` title dropped, and bare figure names made images."""
    text = results_path(path).read_text(encoding="utf-8")
    return _demote(text, drop_title, shift)


def _demote(text: str, drop_title: bool, shift: int) -> str:
    lines = [line for line in text.splitlines() if not line.startswith("<!--")]
    if drop_title and lines and lines[0].startswith("# "):
        lines = lines[1:]
    out = []
    for line in lines:
        if re.match(r"#{1,5} ", line):
            line = "#" * shift + line
        out.append(line)
    return "\n".join(out).strip() + "\n"


@macro
def text_table(path: str) -> str:
    """A table file a benchmark command printed (``results/*.txt``), as written."""
    return results_path(path).read_text(encoding="utf-8").strip() + "\n"


# -- reports regenerated from their JSON by the suite's own formatters -----------------


@macro
def reproduce_report(path: str = "results/reproduce.json") -> str:
    """``softarm reproduce``'s report, written from ``reproduce.json`` by its own writer."""
    from agents.experiments.reproduce import write_report

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "reproduce.md"
        write_report(load_json(path), out)
        return _demote(out.read_text(encoding="utf-8"), True, 1)


@macro
def leaderboard_report(path: str = "results/leaderboard/leaderboard.json") -> str:
    """``softarm leaderboard``'s report, written from its JSON by its own formatter."""
    from agents.experiments.report import format_markdown

    return _demote(format_markdown(load_json(path)), True, 1)


@macro
def robustness_report(path: str = "results/robustness/robustness.json") -> str:
    """``softarm robustness``'s report, written from its JSON by its own formatter."""
    from agents.experiments.robustness import format_markdown

    return _demote(format_markdown(load_json(path)), True, 1)


@macro
def bench_table(path: str) -> str:
    """A ``softarm bench ... --json`` file as the table that command prints."""
    document = load_json(path)
    if document.get("bench") == "koopman":
        from agents.experiments.bench import format_koopman_table

        return format_koopman_table(document) + "\n"
    from soft_shape_envs import bench

    formatter = {
        "env": bench.format_env_table,
        "vector": bench.format_vector_table,
        "vector_threads": bench.format_threads_table,
    }[document["bench"]]
    return formatter(document["rows"]) + "\n"


FULL_ROW_RUNS = 5
"""Runs a leaderboard row has when complete (RL training seeds, identification seeds)."""

PREVIOUS_RL_BOARD = "results/leaderboard_rl/leaderboard.json"
"""The board whose RL rows the headline adds until the RL runs are retrained: its runs
are no longer on the machine that regenerates ``results/leaderboard``."""


@macro
def headline_table(
    path: str = "results/leaderboard/leaderboard.json", rl_from: str | None = PREVIOUS_RL_BOARD
) -> str:
    """The front page's table: final tracking error [cm] (IQM over runs) per task and
    agent of the published leaderboard, the best of each task in bold; the agents of
    ``rl_from``'s board that ``path``'s lacks are added as columns marked ``*``. A row
    with fewer than :data:`FULL_ROW_RUNS` runs (a deterministic baseline's one run
    aside) shows its count in parentheses."""
    from agents.registry import AGENTS, agent_family
    from soft_shape_envs.tables import markdown_table

    rows = list(load_json(path)["rows"])
    agents = list(dict.fromkeys(row["agent"] for row in rows if row["agent"] != "random"))
    added: list[str] = []
    if rl_from is not None and (ROOT / rl_from).is_file():
        rl = {name for name, spec in AGENTS.items() if spec.family == "rl"}
        previous = [r for r in load_json(rl_from)["rows"] if r["agent"] in rl]
        added = [a for a in dict.fromkeys(r["agent"] for r in previous) if a not in agents]
        rows += [r for r in previous if r["agent"] in added]
    tasks = list(dict.fromkeys(row["task"] for row in rows))
    error = {(r["task"], r["agent"]): r["final_error_m_iqm"] for r in rows}
    short = {
        (r["task"], r["agent"]): r["runs"]
        for r in rows
        if r.get("runs", FULL_ROW_RUNS) < FULL_ROW_RUNS and agent_family(r["agent"]) != "baseline"
    }
    table = []
    for task in tasks:
        present = [error[task, a] for a in agents + added if error.get((task, a)) is not None]
        best = min(present)
        cells = []
        for agent in agents + added:
            found = error.get((task, agent))
            text = "-" if found is None else f"{found * 100:.2f}"
            text = f"**{text}**" if found == best else text
            runs = short.get((task, agent))
            cells.append(text if runs is None else f"{text} ({runs})")
        table.append([task, *cells])
    header = ["task", *agents, *(f"{a}*" for a in added)]
    return markdown_table(header, table, ["left"] + ["right"] * (len(agents) + len(added)))


@macro
def discretisation_table(path: str = "results/discretisation.json") -> str:
    """The letters' steady states against the fine-rod limit, per element count [cm]."""
    from soft_shape_envs.tables import markdown_table

    document = load_json(path)
    rows = [
        [
            r["letter"],
            r["n_elements"],
            f"{r['time_step_s']:g}",
            f"{r['statics_to_limit_m'] * 100:.2f}",
            f"{r['simulated_to_limit_m'] * 100:.2f}",
            f"{r['tip_statics_to_limit_m'] * 100:.2f}",
            f"{r['simulated_to_statics_m'] * 1000:.3f}",
            f"{r['drift_last_0p5s_m'] * 1000:.3f}",
        ]
        for r in document["rows"]
    ]
    headers = [
        "letter",
        "elements",
        "dt [s]",
        "closed form to limit [cm]",
        "simulated to limit [cm]",
        "tip, closed form to limit [cm]",
        "simulated to closed form [mm]",
        "motion in the last 0.5 s [mm]",
    ]
    return markdown_table(headers, rows, ["left"] + ["right"] * 7)


# -- tables from the code -------------------------------------------------------------


@macro
def tasks_table() -> str:
    """Every registered task (:data:`soft_shape_envs.tasks.TASKS`), in registry order."""
    from soft_shape_envs.tables import markdown_table
    from soft_shape_envs.tasks import TASKS, task_env_id

    rows = [
        [
            f"`{name}`",
            f"`{task_env_id(name)}`",
            type(task).__name__ + (" (a new target each reset)" if task.resample else ""),
            f"{', '.join(map(str, task.tracked_points))} ({task.goal_dim},)",
            "yes" if task.benchmark else "no",
            task.description,
        ]
        for name, task in TASKS.items()
    ]
    headers = ["target=", "env id", "task", "tracked points (goal)", "leaderboard", "description"]
    return markdown_table(headers, rows)


def docstring_sections(obj: Any) -> dict[str, str]:
    """The ``## Section`` blocks of a docstring written in Markdown (the env's), by title."""
    text = inspect.cleandoc(obj.__doc__ or "")
    sections: dict[str, str] = {}
    for block in re.split(r"^## ", text, flags=re.MULTILINE)[1:]:
        title, _, body = block.partition("\n")
        sections[title.strip()] = _rst_literals(body.strip())
    return sections


def _rst_literals(text: str) -> str:
    """reST's ``literal`` and :role:`name` as Markdown code."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", lambda m: f"`{m.group(1).split('.')[-1]}`", text)
    return text.replace("``", "`")


@macro
def env_section(title: str, shift: int = 1) -> str:
    """One ``## title`` section of ``SoftArmShapeEnv``'s docstring, its subheadings
    moved ``shift`` levels down."""
    from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv

    sections = docstring_sections(SoftArmShapeEnv)
    if title not in sections:
        raise MacroError(f"no section {title!r} in the env docstring; sections: {list(sections)}")
    return _demote(sections[title], False, shift)


def attribute_docs(cls: type) -> dict[str, str]:
    """``name: text`` of the ``Attributes:`` block of ``cls``'s Google-style docstring."""
    text = inspect.cleandoc(cls.__doc__ or "").split("Attributes:", 1)[-1]
    docs: dict[str, str] = {}
    name = None
    for line in text.splitlines():
        match = re.match(r"    (\w+): (.*)", line)
        if match:
            name, docs[match.group(1)] = match.group(1), match.group(2)
        elif name and line.startswith("        "):
            docs[name] += " " + line.strip()
        elif line.strip() and not line.startswith(" "):
            break
    return {key: _rst_literals(value) for key, value in docs.items()}


@macro
def rod_config_table() -> str:
    """Every :class:`~soft_shape_envs.config.RodConfig` field: type, default, meaning."""
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.tables import markdown_table

    docs = attribute_docs(RodConfig)
    rows = []
    for field in fields(RodConfig):
        default = field.default if field.default is not MISSING else "-"
        kind = str(field.type).replace("|", " or ")
        rows.append([f"`{field.name}`", f"`{kind}`", f"`{default!r}`", docs.get(field.name, "")])
    missing = [f.name for f in fields(RodConfig) if f.name not in docs]
    if missing:
        raise MacroError(f"RodConfig fields without a line in its docstring: {missing}")
    return markdown_table(["field", "type", "default", "meaning"], rows)


@macro
def spaces_table() -> str:
    """The action and observation spaces of a real env per task kind, and the layout of
    ``observation`` (:data:`soft_shape_envs.layout.OBSERVATION_LAYOUT`)."""
    import gymnasium as gym

    import soft_shape_envs
    from soft_shape_envs.layout import OBSERVATION_LAYOUT
    from soft_shape_envs.tables import markdown_table

    rows = []
    for target in ("tip", "C"):
        env = gym.make(soft_shape_envs.ENV_ID, target=target, n_elements=5)
        rows.append([f"`{target}`", "action", f"`{env.action_space}`"])
        for key, space in env.observation_space.spaces.items():  # type: ignore[attr-defined]
            rows.append([f"`{target}`", f"observation[`{key}`]", f"`{space}`"])
        env.close()
    spaces = markdown_table(["task", "space", "Gymnasium space"], rows)
    layout = markdown_table(
        ["block", "slice of observation", "size"],
        [
            [f"`{name}`", f"{s.start}-{s.stop - 1}", OBSERVATION_LAYOUT.sizes[name]]
            for name, s in OBSERVATION_LAYOUT.slices.items()
        ],
    )
    size = OBSERVATION_LAYOUT.size
    return f"{spaces}\n\n`observation` holds, in order ({size} values):\n\n{layout}\n"


@macro
def agents_table() -> str:
    """The agent registry (:data:`agents.registry.AGENTS`)."""
    from agents.registry import AGENTS
    from soft_shape_envs.tables import markdown_table

    rows = [
        [f"`{name}`", spec.needs, spec.extra or "-", spec.description]
        for name, spec in AGENTS.items()
    ]
    return markdown_table(["--agent", "built from", "extra", "description"], rows)


@macro
def lifts_table() -> str:
    """The lift registry (:data:`agents.koopman.lifts.LIFTS`)."""
    from agents.koopman.lifts import LIFTS
    from soft_shape_envs.tables import markdown_table

    rows = [
        [f"`{name}`", ", ".join(lift.outputs), lift.agent_name, lift.description]
        for name, lift in LIFTS.items()
    ]
    return markdown_table(["--lift", "outputs y", "agent", "description"], rows)


@macro
def solvers_table() -> str:
    """The QP solver registry (:data:`agents.mpc.qp.QP_SOLVERS`) and what else is installed."""
    from agents.mpc.qp import QP_SOLVERS, solver_names

    registered = ", ".join(f"`{name}`" for name in QP_SOLVERS)
    others = [name for name in solver_names() if name not in QP_SOLVERS]
    rest = ", ".join(f"`{name}`" for name in others) or "none"
    return f"Registered: {registered}. Through `qpsolvers`, installed here: {rest}."


@macro
def cli_commands() -> str:
    """``softarm``'s subcommands and their one-line help, from the parser."""
    from agents.cli import build_parser
    from soft_shape_envs.tables import markdown_table

    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    helps = {choice.dest: choice.help for choice in action._choices_actions}
    rows = [[f"`softarm {name}`", helps.get(name) or ""] for name in action.choices]
    return markdown_table(["command", "what"], rows)


@macro
def code(path: str, language: str = "python") -> str:
    """A file of the repository as a code block (a tutorial module a test runs)."""
    text = results_path(path).read_text(encoding="utf-8").rstrip()
    return f'```{language} title="{Path(path).name}"\n{textwrap.dedent(text)}\n```'


@macro
def letters_table() -> str:
    """The shipped letters (``soft_shape_envs/data/letters.json``): curve, torque needed
    and the steady state's residual to the ideal letter."""
    from soft_shape_envs.shapes import LETTER_CURVES
    from soft_shape_envs.tables import markdown_table
    from soft_shape_envs.targets import letter_library

    rows = []
    for name, entry in letter_library()["letters"].items():
        torque = max(abs(t) for t in entry["torque_densities_n_m_per_m"])
        residual = entry["mean_residual_tracking_points_m"] * 100
        rows.append([name, LETTER_CURVES[name].description, f"{torque:.0f}", f"{residual:.2f}"])
    headers = ["letter", "curve", "torque needed [N*m/m]", "residual to the letter [cm]"]
    return markdown_table(headers, rows, ["left", "left", "right", "right"])


@macro
def letters_bound() -> str:
    """The torque bound [N*m/m] the letters were fitted within."""
    from soft_shape_envs.targets import letter_library

    return f"{letter_library()['bound_n_m_per_m']:.0f}"


@macro
def module_doc(name: str) -> str:
    """The docstring of module ``name``, reST literals as Markdown code."""
    import importlib

    module = importlib.import_module(name)
    if not module.__doc__:
        raise MacroError(f"module {name} has no docstring")
    return _rst_literals(inspect.cleandoc(module.__doc__)) + "\n"


@macro
def class_doc(name: str) -> str:
    """The docstring of ``module:name`` (a class or function) (reST literals as Markdown code)."""
    import importlib

    module, _, attribute = name.partition(":")
    obj = getattr(importlib.import_module(module), attribute)
    return _rst_literals(inspect.cleandoc(obj.__doc__ or "")) + "\n"


def markdown_tables(text: str) -> list[list[dict[str, str]]]:
    """Every table of a Markdown text, as rows of ``{header: cell}``."""
    tables: list[list[dict[str, str]]] = []
    lines = text.splitlines()
    for i in range(len(lines) - 1):
        if lines[i].startswith("|") and re.match(r"\|(\s*:?-+:?\s*\|)+$", lines[i + 1]):
            headers = [cell.strip() for cell in lines[i].strip("|").split("|")]
            rows = []
            for line in lines[i + 2 :]:
                if not line.startswith("|"):
                    break
                cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
                rows.append(dict(zip(headers, cells, strict=False)))
            tables.append(rows)
    return tables


@macro
def table_value(path: str, column: str, **match: str) -> str:
    """The cell ``column`` of the one row whose cells equal ``match`` in a Markdown
    table of a results file (a report written by a script)."""
    text = results_path(path).read_text(encoding="utf-8")
    found = [
        row[column]
        for table in markdown_tables(text)
        for row in table
        if column in row and all(row.get(k.replace("_", " ")) == v for k, v in match.items())
    ]
    if len(found) != 1:
        raise MacroError(f"{match} selects {len(found)} rows with {column!r} in {path}, not 1")
    return found[0].strip("*")


@macro
def setting(path: str) -> str:
    """A default of :class:`agents.mpc.settings.MPCSettings`: ``"adaptation.max_trace"``."""
    from agents.mpc.settings import MPCSettings

    found: Any = MPCSettings()
    for name in path.split("."):
        found = getattr(found, name)
    return f"{found:g}" if isinstance(found, float) else str(found)


@macro
def reproduce_section(title: str, path: str = "results/reproduce.json") -> str:
    """The section of ``softarm reproduce``'s report whose heading starts with ``title``
    (its body, without the heading)."""
    report = reproduce_report(path)
    for block in re.split(r"^#+ ", report, flags=re.MULTILINE):
        heading, _, body = block.partition("\n")
        if heading.startswith(title):
            return body.strip() + "\n"
    raise MacroError(f"no section {title!r} in the reproduction report")


@macro
def leaderboard_html_link(path: str = "results/leaderboard/leaderboard.html") -> str:
    """A link to the leaderboard's interactive HTML page, if the repository has one."""
    if not (ROOT / path).is_file():
        return ""
    return f"The [interactive leaderboard](../{path}) sorts and filters the same rows."


@macro
def file_text(path: str) -> str:
    """A file of the repository as it is (inside a code block the page opens)."""
    return results_path(path).read_text(encoding="utf-8").rstrip()


@macro
def layout_table() -> str:
    """Every module of the packages and every example, with its docstring's first line
    (read with ``ast``, nothing imported), so the layout cannot omit one."""
    from soft_shape_envs.tables import markdown_table

    rows = []
    for folder in ("soft_shape_envs", "agents", "examples"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            doc = (ast.get_docstring(tree) or "").strip().split("\n\n")[0]
            name = path.relative_to(ROOT).as_posix()
            rows.append([f"`{name}`", _rst_literals(" ".join(doc.split()))])
    return markdown_table(["module", "what it is"], rows)


@macro
def value_max(path: str, key: str, scale: float = 1.0, fmt: str = "g", unit: str = "") -> str:
    """The largest of the numbers ``key`` selects, formatted like :func:`value`."""
    numbers = [v for v in select(load_json(path), key) if v is not None]
    if not numbers:
        raise MacroError(f"{key} selects no number in {path}")
    return _format(max(numbers), scale, fmt) + unit


@macro
def mpc_settings_table() -> str:
    """Every field of the ``MPCSettings`` sections: section, field, default, meaning
    (the sections' ``Attributes:`` docstrings)."""
    from agents.mpc import settings
    from soft_shape_envs.tables import markdown_table

    sections = {
        "cost": settings.CostSettings,
        "solver": settings.SolverSettings,
        "adaptation": settings.AdaptationSettings,
        "estimator": settings.EstimatorSettings,
        "delay": settings.DelaySettings,
    }
    rows = []
    for section, cls in sections.items():
        docs = attribute_docs(cls)
        for field in fields(cls):
            default = field.default if field.default is not MISSING else "-"
            if field.default_factory is not MISSING:  # type: ignore[misc]
                default = field.default_factory()  # type: ignore[misc]
            rows.append(
                [f"`{section}`", f"`{field.name}`", f"`{default!r}`", docs.get(field.name, "")]
            )
    return markdown_table(["section", "field", "default", "meaning"], rows)


@macro
def published_policies_table(
    path: str = "results/policies", lost_from: str | None = PREVIOUS_RL_BOARD
) -> str:
    """The RL runs of the result files ``path/<algo>/<task>/seed_<n>.json`` (by default
    the published policies', ``policies/<algo>/<task>/seed_<n>/``): each one's final
    error [cm], beside the final error of the run of the same seed and configuration
    behind ``lost_from``'s row (lost, retrained) and that row's IQM over its 5 seeds
    (None: without those two columns)."""
    from soft_shape_envs.tables import markdown_table

    files = sorted((ROOT / path).glob("*/*/seed_*.json"))
    if not files:
        raise MacroError(f"{path}: no result file <algo>/<task>/seed_<n>.json")
    lost_runs: dict[tuple[str, str, str], float] = {}
    lost_rows: dict[tuple[str, str], float] = {}
    if lost_from is not None:
        board = load_json(lost_from)
        for run in board["runs"]:
            lost_runs[run["agent"], run["task"], run["run"]] = run["summary"]["final_error_m"]
        for row in board["rows"]:
            lost_rows[row["agent"], row["task"]] = row["final_error_m_iqm"]
    table = []
    for file in files:
        document = load_json(str(file.relative_to(ROOT)))
        algo, task, run = document["agent"]["name"], file.parent.name, file.stem
        training = document["training"]
        lost = lost_runs.get((algo, task, run))
        row = lost_rows.get((algo, task))
        table.append(
            [
                algo,
                task,
                run,
                f"{document['summary']['final_error_m'] * 100:.2f}",
                *(
                    ["-" if lost is None else f"{lost * 100:.2f}"]
                    + ["-" if row is None else f"{row * 100:.2f}"]
                    if lost_from is not None
                    else []
                ),
                f"{training['samples']:,}",
                "-" if training["wall_clock_s"] is None else f"{training['wall_clock_s'] / 60:.0f}",
                document["provenance"]["commit"],
            ]
        )
    header = [
        "algorithm",
        "task",
        "run",
        "final error [cm]",
        *(["lost run's [cm]", "its row's IQM [cm]"] if lost_from is not None else []),
        "env steps",
        "training [min]",
        "evaluated at",
    ]
    return markdown_table(header, table, ["left"] * 3 + ["right"] * (len(header) - 4) + ["left"])


@macro
def learning_curves_table(
    tasks: str, every: int, path: str = "results/leaderboard/submitted", rows: str = ""
) -> str:
    """The learning curves of the result files ``path/<row>/<task>/seed_<n>.json`` of
    ``tasks`` (comma-separated) and of the rows named in ``rows`` (comma-separated; empty:
    every row): one line per run, its evaluation error [cm] at every ``every`` env steps
    (the last training-time evaluation of ``training.learning_curve`` at or before the
    mark and after the previous one; - if none), its final error by the board's protocol
    and its training wall-clock."""
    from soft_shape_envs.tables import markdown_table

    wanted = {name for name in rows.split(",") if name}
    files = sorted(
        file
        for task in tasks.split(",")
        for file in (ROOT / path).glob(f"*/{task}/seed_*.json")
        if not wanted or file.parent.parent.name in wanted
    )
    if not files:
        raise MacroError(f"{path}: no result file <row>/<{tasks}>/seed_<n>.json of rows {rows!r}")
    documents = [load_json(str(file.relative_to(ROOT))) for file in files]
    last = max(point["env_steps"] for d in documents for point in d["training"]["learning_curve"])
    marks = list(range(every, last + 1, every))
    table = []
    for file, document in zip(files, documents, strict=True):
        curve = document["training"]["learning_curve"]
        cells = []
        for mark in marks:
            seen = [p for p in curve if mark - every < p["env_steps"] <= mark]
            cells.append(f"{seen[-1]['final_error_m'] * 100:.1f}" if seen else "-")
        wall_clock_s = document["training"]["wall_clock_s"]
        table.append(
            [
                file.parent.parent.name,
                file.parent.name,
                file.stem,
                *cells,
                f"{document['summary']['final_error_m'] * 100:.2f}",
                "-" if wall_clock_s is None else f"{wall_clock_s:,.0f}",
            ]
        )
    header = ["row", "task", "run", *(f"{m // 1000}k" for m in marks)]
    header += ["final [cm]", "training [s]"]
    return markdown_table(header, table, ["left"] * 3 + ["right"] * (len(header) - 3))


@macro
def training_budget_table(path: str = "results/leaderboard/submitted") -> str:
    """Where the training budget of the result files under ``path`` went: per row and
    task, its runs, each run's samples (env steps, identification samples or expert
    labels) and the median and total training wall-clock of its runs. A training that
    serves several rows (one student ranked on every task, a checkpoint ranked as a
    shorter budget's run) is on each of their lines, so the lines do not add up."""
    from statistics import median

    from soft_shape_envs.tables import markdown_table

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for file in sorted((ROOT / path).glob("*/*/*.json")):
        document = load_json(str(file.relative_to(ROOT)))
        groups.setdefault((file.parent.parent.name, file.parent.name), []).append(document)
    if not groups:
        raise MacroError(f"{path}: no result file <row>/<task>/<run>.json")
    table = []
    for (row, task), documents in groups.items():
        clocks = [d["training"]["wall_clock_s"] for d in documents]
        known = [c for c in clocks if c is not None]
        samples = sorted({d["training"]["samples"] for d in documents} - {None})
        kind = documents[0]["training"]["samples_kind"]
        table.append(
            [
                row,
                task,
                documents[0]["agent"]["family"],
                len(documents),
                f"{', '.join(f'{n:,}' for n in samples)} {kind}" if samples else "-",
                f"{median(known) / 60:.0f}" if known else "-",
                f"{sum(known) / 3600:.2f}" if known else "-",
            ]
        )
    header = ["row", "task", "family", "runs", "samples per run", "median [min]", "total [h]"]
    return markdown_table(header, table, ["left"] * 3 + ["right"] * 4)


@macro
def distilled_table(path: str = "results/leaderboard/submitted/distilled") -> str:
    """The published distilled students (``policies/distilled/*.npz``), one row each from
    their result files: the final error [cm] on the held-out targets (IQM, mean and
    worst of the 20) and on the letters, the expert labels and DAgger's wall-clock."""
    from agents.experiments.statistics import interquartile_mean
    from soft_shape_envs.tables import markdown_table

    heldout = sorted((ROOT / path / "heldout").glob("*.json"))
    if not heldout:
        raise MacroError(f"{path}/heldout: no result file")
    table = []
    for file in heldout:
        document = load_json(f"{path}/heldout/{file.name}")
        errors = [e["final_error_m"] * 100 for e in document["episodes"]]
        letters = [
            f"{load_json(f'{path}/{task}/{file.name}')['summary']['final_error_m'] * 100:.2f}"
            for task in ("C", "S", "U")
        ]
        training = document["training"]
        table.append(
            [
                file.name.removesuffix(".json"),
                f"{interquartile_mean(errors):.3f}",
                f"{sum(errors) / len(errors):.3f}",
                f"{max(errors):.2f}",
                *letters,
                f"{training['samples']:,}",
                f"{training['wall_clock_s'] / 60:.0f}",
            ]
        )
    header = ["student", "held-out IQM", "mean", "worst", "C", "S", "U"]
    header += ["expert labels", "DAgger [min]"]
    return markdown_table(header, table, ["left"] + ["right"] * 8)


@macro
def split_comparison_table(
    train: str = "results/her_train_split",
    heldout: str = "results/leaderboard/submitted/sac/heldout",
) -> str:
    """The goal task's runs on the two target splits, one line per run that has both
    files: the final error [cm] (IQM, mean and worst over the episodes) on targets of
    its training split (``softarm evaluate --json`` files ``train/seed_<n>.json``) and
    on the 20 held-out targets (result files ``heldout/seed_<n>.json``)."""
    from agents.experiments.statistics import interquartile_mean
    from soft_shape_envs.tables import markdown_table

    def errors_cm(path: str, key: str) -> list[float]:
        return [e["final_error_m"] * 100 for e in load_json(path)[key]]

    runs = sorted(
        file.stem
        for file in (ROOT / train).glob("seed_*.json")
        if (ROOT / heldout / file.name).is_file()
    )
    if not runs:
        raise MacroError(f"no run seed_<n> with both {train}/ and {heldout}/ files")
    table = []
    for run in runs:
        cells = [run]
        for errors in (
            errors_cm(f"{train}/{run}.json", "episodes_detail"),
            errors_cm(f"{heldout}/{run}.json", "episodes"),
        ):
            mean = sum(errors) / len(errors)
            cells += [f"{interquartile_mean(errors):.2f}", f"{mean:.2f}", f"{max(errors):.2f}"]
        table.append(cells)
    header = ["run", "training IQM", "mean", "worst", "held-out IQM", "mean", "worst"]
    return markdown_table(header, table, ["left"] + ["right"] * 6)


ROBUSTNESS_GOALS = (
    ("letters, 5 mm noise (worst)", ("C", "S", "U"), ("noise 5 mm",), 0.01),
    ("held-out, 1 mm noise (worst)", "heldout", ("noise 1 mm",), 0.01),
    ("tip, E x0.85 / x1.15 / 0.05 kg", ("tip",), ("E x0.85", "E x1.15", "payload 0.05 kg"), 0.01),
)
"""The robustness goals of issue #29: a label, the tasks (``"heldout"``: every held-out
target), the perturbations, and the bound on the worst cell [m]."""


@macro
def robustness_goals(
    path: str = "results/robustness/robustness.json",
    agents: tuple[str, ...] = (
        "koopman-mpc-strain",
        "koopman-mpc-strain-adaptive",
        "koopman-mpc-strain-fast",
    ),
) -> str:
    """Per agent, the worst cell [cm] of each robustness goal (met: below its bound),
    and the grid's divergences."""
    from soft_shape_envs.tables import markdown_table

    cells = load_json(path)["rows"]
    table = []
    for agent in agents:
        mine = [c for c in cells if c["agent"] == agent]
        if not mine:
            raise MacroError(f"{path}: no cell of {agent}")
        row = [agent]
        for _, tasks, perturbations, bound in ROBUSTNESS_GOALS:
            errors = [
                c["final_error_m"]
                for c in mine
                if c["perturbation"] in perturbations
                and (c["task"].startswith("heldout-") if tasks == "heldout" else c["task"] in tasks)
            ]
            worst = max(errors)
            row.append(f"{worst * 100:.2f} ({'met' if worst < bound else 'missed'})")
        row.append(str(sum(int(c["diverged"]) for c in mine)))
        table.append(row)
    header = ["agent", *(label for label, *_ in ROBUSTNESS_GOALS), "diverged cells"]
    return markdown_table(header, table, ["left"] + ["right"] * (len(ROBUSTNESS_GOALS) + 1))


@macro
def evaluations_table(folder: str) -> str:
    """The ``softarm evaluate --json`` files of ``folder``: agent, the env arguments
    beyond the target, episode length, the time from which the error stays below 1 cm
    (- if it does not) and the final error [cm]."""
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.tables import markdown_table

    files = sorted((ROOT / folder).glob("*.json"))
    if not files:
        raise MacroError(f"{folder}: no softarm evaluate --json file")
    table = []
    for file in files:
        document = load_json(str(file.relative_to(ROOT)))
        kwargs = dict(document["env_kwargs"])
        steps = kwargs.pop("max_episode_steps", None)
        kwargs.pop("target", None)
        period_s = float(kwargs.get("control_period_s", RodConfig().control_period_s))
        settled = document["time_to_1cm_s"]
        table.append(
            [
                document["agent"],
                ", ".join(f"{k}={v}" for k, v in kwargs.items()) or "nominal",
                "-" if steps is None else f"{steps * period_s:g} s",
                "-" if settled is None else f"{settled:.2f} s",
                f"{document['final_error_m'] * 100:.2f}",
            ]
        )
    header = ["agent", "arm", "episode", "within 1 cm from", "final error [cm]"]
    return markdown_table(header, table, ["left", "left", "right", "right", "right"])
