"""The leaderboard page: one static HTML file from ``leaderboard.json`` (and, if given,
the robustness grid's ``robustness.json``) that opens from disk with no server and no
network (inline CSS, plain JavaScript, figures by relative path or embedded).

The page shows

- the board: a line per row of the document (task x agent), sorted by a click on a
  column header and filtered by task and by agent family (:func:`agent_family`); a
  click on a line opens the runs behind it (each run's final error, evaluation seeds,
  source, training samples and wall-clock) and the row's fields no column shows;
- the figures beside the JSON (every PNG there and every PNG the document names, the
  known ones first: :data:`FIGURE_ORDER`), captioned;
- the document's other lists of records (``equal_samples``, ``plateau``, any new one)
  as tables, and its provenance (commit, versions, config, budget);
- with a robustness document, its grid: the mean final error [cm] of each agent (and
  run) per task group and perturbation
  (:func:`agents.experiments.robustness.summary_table`), under the same filters.

Every text taken from a document is HTML-escaped: an agent's name is a plugin's choice.
A field a document lacks shows as ``n/a``; fields the page does not know are listed, not
dropped. The view is also set by the URL fragment (or query), and the page writes its
state back there, so a view can be linked: ``leaderboard.html#task=C&family=rl&
sort=final_error_m_iqm&order=asc`` (the grid's sort: ``grid-sort``, ``grid-order``;
``open=C:ppo,tip:sac`` opens those rows' runs).

:func:`screenshot_page` and :func:`rendered_dom` run the page in headless Chromium.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from agents.experiments.report import _cm, _count, _seconds, labelled_colour
from agents.experiments.robustness import PERTURBATIONS, summary_table
from agents.registry import AGENT_FAMILIES, LABEL_SEPARATOR, registered_spec
from agents.registry import agent_family as registered_family
from soft_shape_envs.provenance import atomic_write_bytes, atomic_write_text

PAGE_NAME = "leaderboard.html"
"""The page's file name beside ``leaderboard.md``."""


FIGURE_ORDER = (
    "final_error",
    "performance_profile",
    "probability_of_improvement",
    "learning_curves",
    "equal_samples",
    "final_shapes",
    "robustness",
)
"""Name prefixes of the known figures, in the page's order; other PNGs follow by name."""

FIGURE_CAPTIONS = {
    "final_error": "Final tracking error per task: IQM and 95 % CI of each agent",
    "performance_profile": "Performance profiles of the final tracking error",
    "probability_of_improvement": "Probability of improvement between the best rows",
    "learning_curves": "Learning curves: RL evaluation error against env steps, "
    "Koopman-MPC's result and sample count marked",
    "equal_samples": "At equal sample counts",
    "final_shapes": "Final tracking points on C, S and U",
    "robustness": "Robustness grid: final error per agent, task and perturbation",
}

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")


def agent_family(row: Mapping[str, Any]) -> str:
    """The family of a row's agent: its ``family`` field (a result file's, which the
    board checks against the registry), else the registry's
    (:func:`agents.registry.agent_family`; ``"other"`` for an agent not registered)."""
    family = row.get("family")
    if isinstance(family, str) and family:
        return family
    return registered_family(str(row.get("agent", "")))


@dataclass(frozen=True)
class PageInput:
    """A document the page shows and the folder its figures are in.

    Attributes:
        document: a ``leaderboard.json`` or ``robustness.json`` document.
        folder: the folder of the JSON file (its PNGs are the page's figures).
    """

    document: Mapping[str, Any]
    folder: Path


def read_page_input(path: Path | str, expected_format: str) -> PageInput:
    """Load the JSON document at ``path`` (``ValueError`` for a file that is not JSON,
    not an object with a ``rows`` list, or of another ``format``)."""
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not JSON: {error}") from None
    if not isinstance(document, dict) or not isinstance(document.get("rows"), list):
        raise ValueError(f"{path} has no 'rows' list: not a {expected_format} document")
    found = document.get("format", expected_format)
    if found != expected_format:
        raise ValueError(f"{path} is a {found!r} document, expected {expected_format!r}")
    return PageInput(document, path.parent)


def _mapping(value: Any) -> Mapping[str, Any]:
    """``value`` if it is a JSON object, else an empty one (a field a document lacks)."""
    return value if isinstance(value, dict) else {}


def _fixed(value: Any, digits: int = 2) -> str:
    return "n/a" if not isinstance(value, int | float) else f"{value:.{digits}f}"


def _general(value: Any) -> str:
    """Any JSON value as short text: numbers to 4 significant digits, lists joined."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return ", ".join(_general(v) for v in value)
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


def _sort_value(value: Any) -> str:
    """A cell's ``data-v``: the number itself (sorted numerically) or '' (sorted last)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return ""
    return repr(value)


@dataclass(frozen=True)
class _Column:
    """A board column: its sort key (a row field), header and cell text (main, note)."""

    key: str
    header: str
    cell: Callable[[Mapping[str, Any]], tuple[str, str]]
    numeric: bool = True
    shows: tuple[str, ...] = ()  # the other row fields the cell shows


def _ci(row: Mapping[str, Any], stem: str, text: Callable[[Any], str]) -> tuple[str, str]:
    low, high = row.get(f"{stem}_ci_low"), row.get(f"{stem}_ci_high")
    note = "" if low is None and high is None else f"[{text(low)}, {text(high)}]"
    return text(row.get(f"{stem}_iqm")), note


def _runs_text(row: Mapping[str, Any]) -> tuple[str, str]:
    runs, episodes = row.get("runs"), row.get("episodes")
    if not isinstance(runs, int) or not isinstance(episodes, int):
        return _general(runs), ""
    return f"{runs} \u00d7 {episodes // max(runs, 1)}", ""


SAMPLE_KINDS = {"identification samples": "ident.", "env steps": "steps", "none": ""}
"""The short note under a row's training samples, per ``training_samples_kind``."""


def _samples_text(row: Mapping[str, Any]) -> tuple[str, str]:
    kind = _general(row.get("training_samples_kind"))
    return _count(row.get("training_samples")), SAMPLE_KINDS.get(kind, kind)


def _time_text(row: Mapping[str, Any]) -> tuple[str, str]:
    if "time_to_1cm_s" not in row:
        return "n/a", ""
    value = row["time_to_1cm_s"]
    return ("never", "") if value is None else (_fixed(value), "")


COLUMNS = (
    _Column("task", "task", lambda r: (_general(r.get("task")), ""), numeric=False),
    _Column("agent", "agent", lambda r: (_general(r.get("agent")), ""), numeric=False),
    _Column("family", "family", lambda r: (agent_family(r), ""), numeric=False),
    _Column(
        "final_error_m_iqm",
        "final error IQM (cm) [95 % CI]",
        lambda r: _ci(r, "final_error_m", _cm),
        shows=("final_error_m_ci_low", "final_error_m_ci_high"),
    ),
    _Column(
        "final_error_m",
        "mean \u00b1 std (cm)",
        lambda r: (f"{_cm(r.get('final_error_m'))} \u00b1 {_cm(r.get('final_error_m_std'))}", ""),
        shows=("final_error_m_std",),
    ),
    _Column(
        "success_rate_iqm",
        "success IQM [95 % CI]",
        lambda r: _ci(r, "success_rate", _fixed),
        shows=("success_rate_ci_low", "success_rate_ci_high"),
    ),
    _Column("time_to_1cm_s", "time to 1 cm (s)", _time_text),
    _Column("episode_return", "return", lambda r: (_general(r.get("episode_return")), "")),
    _Column(
        "training_samples",
        "training samples",
        _samples_text,
        shows=("training_samples_kind",),
    ),
    _Column(
        "training_wall_clock_s",
        "training wall-clock",
        lambda r: (_seconds(r.get("training_wall_clock_s")), ""),
    ),
    _Column(
        "control_ms_median",
        "control (ms/step)",
        lambda r: (_fixed(r.get("control_ms_median")), ""),
    ),
    _Column("runs", "runs \u00d7 episodes", _runs_text, shows=("episodes",)),
)
"""The board's columns, in order (a row's other fields are listed under its runs)."""

_SHOWN_FIELDS = {c.key for c in COLUMNS} | {k for c in COLUMNS for k in c.shows} | {"family"}


def _escape(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _agent_colour(name: str) -> str:
    """The agent's registered figure colour as ``#rrggbb`` (grey if unregistered)."""
    from matplotlib.colors import to_hex

    spec = registered_spec(name)
    try:
        if spec is None:
            return "#9aa0a6"
        labelled = LABEL_SEPARATOR in name
        return to_hex(labelled_colour(spec.colour) if labelled else spec.colour)
    except ValueError:
        return "#9aa0a6"


def _header_cells(columns: Sequence[tuple[str, str, bool, str]]) -> str:
    """``<th>`` s of (key, header, numeric, tooltip) columns, each a sort button."""
    cells = []
    for key, header, numeric, tooltip in columns:
        kind = "num" if numeric else "text"
        title = f' title="{_escape(tooltip)}"' if tooltip else ""
        cells.append(
            f'<th scope="col" data-key="{_escape(key)}" data-type="{kind}" aria-sort="none"'
            f' class="{kind}"{title}><button type="button">{_escape(header)}'
            '<span class="arrow" aria-hidden="true"></span></button></th>'
        )
    return "<tr>" + "".join(cells) + "</tr>"


def _cell(column: _Column, row: Mapping[str, Any], best: bool) -> str:
    """One ``<td>`` of the board: the column's text (and note), its raw value to sort."""
    main, note = column.cell(row)
    classes = ["num"] if column.numeric else []
    if best:
        classes.append("best")
    value = row.get(column.key)
    if column.key == "family":
        value = agent_family(row)
        main = f'<span class="family family-{_escape(main)}">{_escape(main)}</span>'
    elif column.key == "agent":
        dot = f'<span class="dot" style="background:{_agent_colour(str(value))}"></span>'
        main = dot + _escape(main)
    else:
        main = _escape(main)
    if column.key == "final_error_m_iqm" and isinstance(row.get("diverged"), int):
        if row["diverged"]:
            main += f' <span class="warn" title="{row["diverged"]} diverged episode(s)">!</span>'
    sort = _sort_value(value) if column.numeric else _escape(_general(value))
    text = main + (f' <span class="note">{_escape(note)}</span>' if note else "")
    return f'<td class="{" ".join(classes)}" data-v="{sort}">{text}</td>'


def _best_rows(rows: Sequence[Mapping[str, Any]]) -> set[int]:
    """Indices of the rows with the lowest final-error IQM of their task."""
    best: dict[Any, tuple[float, int]] = {}
    for index, row in enumerate(rows):
        value = row.get("final_error_m_iqm")
        if isinstance(value, int | float) and math.isfinite(value):
            task = row.get("task")
            if task not in best or value < best[task][0]:
                best[task] = (float(value), index)
    return {index for _, index in best.values()}


RUN_FIELDS_SHOWN = frozenset(
    {
        "agent",
        "task",
        "run",
        "summary",
        "episodes",
        "learning_curve",
        "hyperparams",
        "hyperparams_file",
        "source",
        "training_samples",
        "training_samples_kind",
        "training_wall_clock_s",
    }
)
"""The fields of a run that its line in a row's run table shows (or that are too long
for it); any other plain field gets a column of its own."""


def _run_table(runs: Sequence[Mapping[str, Any]]) -> str:
    """The runs behind a row: final error (mean +- std over its episodes) and where each
    run came from."""
    if not runs:
        return '<p class="muted">No runs recorded for this row.</p>'
    headers = (
        "run",
        "final error (cm)",
        "success",
        "time to 1 cm (s)",
        "evaluation seeds",
        "training samples",
        "training wall-clock",
        "source",
        "hyperparameters",
    )
    extra = [  # a run's other plain fields (a seed, a result file, ...) as more columns
        key
        for key in dict.fromkeys(k for run in runs for k in run)
        if key not in RUN_FIELDS_SHOWN
        and not any(isinstance(r.get(key), dict | list) for r in runs)
    ]
    lines = []
    for run in runs:
        summary = _mapping(run.get("summary"))
        episodes = [e for e in run.get("episodes") or [] if isinstance(e, dict)]
        seeds = [e["seed"] for e in episodes if "seed" in e]
        time_to = summary.get("time_to_1cm_s", "n/a")  # None: never within 1 cm
        cells = (
            _general(run.get("run")),
            f"{_cm(summary.get('final_error_m'))} \u00b1 {_cm(summary.get('final_error_m_std'))}",
            _fixed(summary.get("success_rate")),
            "never" if time_to is None else _fixed(time_to),
            _general(seeds) or "n/a",
            _count(run.get("training_samples")),
            _seconds(run.get("training_wall_clock_s")),
            _general(run.get("source")),
            _general(run.get("hyperparams_file")),
            *(_record_value(key, run.get(key))[0] for key in extra),
        )
        lines.append("<tr>" + "".join(f"<td>{_escape(c)}</td>" for c in cells) + "</tr>")
    head = "".join(
        f'<th scope="col">{_escape(h)}</th>' for h in [*headers, *map(_record_header, extra)]
    )
    return (
        f'<table class="runs"><thead><tr>{head}</tr></thead><tbody>{"".join(lines)}</tbody></table>'
    )


def _other_fields(row: Mapping[str, Any]) -> str:
    """The row's fields that no column shows, as a definition list."""
    items = [
        f"<div><dt>{_escape(_record_header(key))}</dt>"
        f"<dd>{_escape(_record_value(key, value)[0])}</dd></div>"
        for key, value in row.items()
        if key not in _SHOWN_FIELDS
    ]
    return f'<dl class="fields">{"".join(items)}</dl>' if items else ""


def _board_entry(
    index: int, row: Mapping[str, Any], runs: Sequence[Mapping[str, Any]], best: bool
) -> str:
    """A row's ``<tbody>``: its line and, hidden until the line is clicked, its runs."""
    cells = "".join(_cell(c, row, best and c.key == "final_error_m_iqm") for c in COLUMNS)
    toggle = (
        '<td class="toggle"><button type="button" aria-expanded="false" '
        'aria-label="runs of this row">\u25b8</button></td>'
    )
    attributes = {"task": row.get("task"), "agent": row.get("agent"), "family": agent_family(row)}
    data = "".join(f' data-{k}="{_escape(_general(v))}"' for k, v in attributes.items())
    return (
        f'<tbody class="entry" data-i="{index}"{data}><tr class="line">{toggle}{cells}</tr>'
        f'<tr class="detail" hidden><td colspan="{len(COLUMNS) + 1}">'
        f"<h4>{len(runs)} run{'s' if len(runs) != 1 else ''} behind this row</h4>"
        f"{_run_table(runs)}{_other_fields(row)}</td></tr></tbody>"
    )


def _board_table(document: Mapping[str, Any]) -> str:
    """The sortable board: one ``<tbody>`` per row (its line and its hidden runs)."""
    rows = [row for row in document["rows"] if isinstance(row, dict)]
    by_row: dict[tuple[Any, Any], list[Mapping[str, Any]]] = {}
    for run in document.get("runs") or []:
        if isinstance(run, dict):
            by_row.setdefault((run.get("task"), run.get("agent")), []).append(run)
    best = _best_rows(rows)
    bodies = [
        _board_entry(i, row, by_row.get((row.get("task"), row.get("agent")), []), i in best)
        for i, row in enumerate(rows)
    ]
    header = _header_cells([(c.key, c.header, c.numeric, "") for c in COLUMNS])
    header = header.replace("<tr>", '<tr><th class="toggle" aria-label="runs"></th>', 1)
    return f'<table class="board" id="board"><thead>{header}</thead>{"".join(bodies)}</table>'


def _grid_config(document: Mapping[str, Any]) -> list[str]:
    """The grid's perturbation names (``ValueError`` naming a missing config key)."""
    config = _mapping(document.get("config"))
    for key in ("agents", "tasks", "perturbations"):
        if key not in config:
            raise ValueError(f"the robustness document has no config.{key}")
    names = list(config["perturbations"])  # a JSON file sorts them: the registry's order
    return [n for n in PERTURBATIONS if n in names] + [n for n in names if n not in PERTURBATIONS]


def _heat(error_m: float) -> str:
    """A light background from green (0.01 cm) to red (100 cm), log-scaled."""
    position = (math.log10(max(error_m * 100, 1e-2)) + 2) / 4
    return f"hsl({130 * (1 - min(position, 1.0)):.0f}, 65%, 90%)"


def _perturbation_text(settings: Any) -> str:
    """A perturbation's env arguments as ``key=value, ...`` (none: Table I, nominal)."""
    if not isinstance(settings, dict):
        return _general(settings)
    return ", ".join(f"{k}={_general(v)}" for k, v in settings.items()) or "Table I"


def _grid_table(document: Mapping[str, Any]) -> str:
    """The robustness grid: a line per agent (and run) and task group, a column per
    perturbation; a cell is the mean final error [cm] (held-out: the worst in brackets,
    ``!``: a divergence)."""
    perturbations = _grid_config(document)
    lines: dict[tuple[str, str, str], dict[str, Mapping[str, Any]]] = {}
    for entry in summary_table(document):
        key = (entry["agent"], entry["run"], entry["group"])
        lines.setdefault(key, {})[entry["perturbation"]] = entry
    bodies = []
    for index, ((agent, run, group), cells) in enumerate(lines.items()):
        task = "heldout" if group.startswith("held-out") else group
        family = agent_family({"agent": agent})
        note = "" if run == "-" else f' <span class="note">{_escape(run)}</span>'
        text = [
            f'<td data-v="{_escape(agent)}"><span class="dot" '
            f'style="background:{_agent_colour(agent)}"></span>{_escape(agent)}{note}</td>',
            f'<td data-v="{_escape(group)}">{_escape(group)}</td>',
        ]
        for name in perturbations:
            cell = cells.get(name)
            if cell is None:
                text.append('<td class="num" data-v="">-</td>')
                continue
            value = _escape(f"{cell['final_error_m'] * 100:.2f}")
            if cell["diverged"]:
                value += ' <span class="warn">!</span>'
            if group.startswith("held-out"):
                worst = f"({cell['worst_final_error_m'] * 100:.1f})"
                value += f'<br><span class="note">{_escape(worst)}</span>'
            text.append(
                f'<td class="num heat" style="background:{_heat(cell["final_error_m"])}" '
                f'data-v="{_sort_value(cell["final_error_m"])}">{value}</td>'
            )
        bodies.append(
            f'<tbody class="entry" data-i="{index}" data-task="{_escape(task)}" '
            f'data-agent="{_escape(agent)}" data-family="{_escape(family)}">'
            f'<tr class="line">{"".join(text)}</tr></tbody>'
        )
    settings = document["config"]["perturbations"]
    columns = [("agent", "agent (run)", False, ""), ("task", "task", False, "")]
    columns += [(name, name, True, _perturbation_text(settings[name])) for name in perturbations]
    return (
        f'<table class="board grid" id="grid" data-prefix="grid-"><thead>'
        f"{_header_cells(columns)}</thead>{''.join(bodies)}</table>"
    )


def _png_names(value: Any) -> Iterator[str]:
    """Every string in a JSON value that names a PNG file."""
    if isinstance(value, str) and value.lower().endswith(".png"):
        yield value
    elif isinstance(value, dict):
        for item in value.values():
            yield from _png_names(item)
    elif isinstance(value, list):
        for item in value:
            yield from _png_names(item)


def _figure_rank(stem: str) -> tuple[int, str]:
    ranks = [i for i, prefix in enumerate(FIGURE_ORDER) if stem.startswith(prefix)]
    return (ranks[0] if ranks else len(FIGURE_ORDER), stem)


def figure_caption(stem: str) -> str:
    """The caption of the figure ``<stem>.png`` (a known one's, else its name)."""
    if stem in FIGURE_CAPTIONS:
        return FIGURE_CAPTIONS[stem]
    if stem.startswith("learning_curves_"):
        return f"Learning curves of {stem.removeprefix('learning_curves_').upper()}"
    for prefix, caption in FIGURE_CAPTIONS.items():
        if stem.startswith(prefix + "_"):
            return f"{caption} ({stem.removeprefix(prefix + '_').replace('_', ' ')})"
    return stem.replace("_", " ").capitalize()


def page_figures(source: PageInput, exclude: Sequence[Path] = ()) -> list[Path]:
    """The PNGs of ``source``: those its document names (relative to its folder) and
    those in its folder, once each, known ones first (:data:`FIGURE_ORDER`)."""
    named = [source.folder / name for name in _png_names(source.document)]
    found = {p.resolve(): p for p in [*named, *sorted(source.folder.glob("*.png"))] if p.is_file()}
    skipped = {p.resolve() for p in exclude}
    figures = [path for key, path in found.items() if key not in skipped]
    return sorted(figures, key=lambda p: _figure_rank(p.stem))


def _figure_source(path: Path, page_dir: Path, embed: bool) -> str:
    if embed:
        return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")
    return quote(Path(os.path.relpath(path.resolve(), page_dir.resolve())).as_posix())


def _figures(paths: Sequence[Path], page_dir: Path, embed: bool) -> str:
    """The figures as captioned cards, each a link to the full-size image."""
    cards = []
    for path in paths:
        source, caption = _figure_source(path, page_dir, embed), figure_caption(path.stem)
        cards.append(
            f'<figure><a href="{_escape(source)}" target="_blank" rel="noopener">'
            f'<img src="{_escape(source)}" alt="{_escape(caption)}"></a>'
            f"<figcaption>{_escape(caption)} <code>{_escape(path.name)}</code></figcaption>"
            "</figure>"
        )
    return f'<div class="figures">{"".join(cards)}</div>' if cards else ""


RECORD_TITLES = {
    "equal_samples": (
        "At equal sample counts",
        "Each RL algorithm's evaluation during training at the learning-curve point nearest "
        "to each Koopman model's identification samples, beside that Koopman-MPC's final "
        "error.",
    ),
    "plateau": (
        "Learning-curve plateau",
        "Median evaluation error over the last tenth of training against 70-80 % of it.",
    ),
}
"""Title and description of the document's known lists of records."""


def _record_header(key: str) -> str:
    words = key.split("_")
    if "m" in words:
        return " ".join(w for w in words if w != "m") + " (cm)"
    return " ".join(words)


def _record_value(key: str, value: Any) -> tuple[str, Any]:
    """A record's cell text and sort value (metres as centimetres, counts shortened)."""
    metres = "m" in key.split("_")
    if isinstance(value, list):
        return ", ".join(_record_value(key, v)[0] for v in value), None
    if metres and isinstance(value, int | float) and not isinstance(value, bool):
        return _cm(value), value
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1000:
        return _count(value), value
    return _general(value), value


def _records(key: str, records: Sequence[Mapping[str, Any]]) -> str:
    """A list of records (``equal_samples``, ``plateau``, a new one) as a table whose
    columns are the records' keys."""
    title, description = RECORD_TITLES.get(key, (key.replace("_", " ").capitalize(), ""))
    keys = list(dict.fromkeys(k for record in records for k in record))
    keys.sort(key=lambda k: (k != "task", "agent" not in k))  # stable: the rest as found
    head = "".join(f'<th scope="col">{_escape(_record_header(k))}</th>' for k in keys)
    lines = []
    for record in records:
        cells = [_record_value(k, record.get(k)) for k in keys]
        lines.append(
            "<tr>"
            + "".join(
                f'<td class="{"num" if isinstance(v, int | float) else ""}">{_escape(t)}</td>'
                for t, v in cells
            )
            + "</tr>"
        )
    return (
        f'<details class="records" id="{_escape(key)}"><summary>{_escape(title)} '
        f'<span class="note">{len(records)} rows</span></summary>'
        + (f'<p class="muted">{_escape(description)}</p>' if description else "")
        + f'<div class="scroll"><table class="plain"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(lines)}</tbody></table></div></details>"
    )


def _record_lists(document: Mapping[str, Any]) -> str:
    return "".join(
        _records(key, value)
        for key, value in document.items()
        if key not in ("rows", "runs")
        and isinstance(value, list)
        and value
        and all(isinstance(v, dict) for v in value)
    )


def _provenance(document: Mapping[str, Any], title: str) -> str:
    """Every other top-level field of a document (commit, versions, config, budget, ...)."""
    items = []
    for key, value in document.items():
        if key in ("rows", "runs") or (
            isinstance(value, list) and value and isinstance(value[0], dict)
        ):
            continue
        if isinstance(value, dict | list):
            text = f"<pre>{_escape(json.dumps(value, indent=2, sort_keys=True))}</pre>"
        else:
            text = _escape(_general(value))
        items.append(f"<div><dt>{_escape(key)}</dt><dd>{text}</dd></div>")
    return (
        f'<details class="provenance"><summary>{_escape(title)}</summary>'
        f'<dl class="fields wide">{"".join(items)}</dl></details>'
    )


def _chips(name: str, label: str, values: Sequence[tuple[str, str]]) -> str:
    """A filter's buttons: ``all`` and one per (value, text)."""
    buttons = [("all", "all"), *values]
    return (
        f'<div class="filter" role="group" aria-label="{_escape(label)}">'
        f'<span class="label">{_escape(label)}</span>'
        + "".join(
            f'<button type="button" class="chip" data-filter="{name}" '
            f'data-value="{_escape(value)}" aria-pressed="{str(value == "all").lower()}">'
            f"{_escape(text)}</button>"
            for value, text in buttons
        )
        + "</div>"
    )


def _filters(rows: Sequence[Mapping[str, Any]], config: Mapping[str, Any]) -> str:
    """The task filter (the config's tasks, then any other a row has) and the family one."""
    tasks_listed = config.get("tasks")
    listed: list[Any] = tasks_listed if isinstance(tasks_listed, list) else []
    tasks = list(dict.fromkeys(_general(t) for t in [*listed, *(r.get("task") for r in rows)]))
    present = {agent_family(row) for row in rows}
    families = [f for f in AGENT_FAMILIES if f in present] + sorted(present - set(AGENT_FAMILIES))
    return (
        '<div class="filters">'
        + _chips("task", "Task", [(t, t) for t in tasks])
        + _chips("family", "Agent family", [(f, f) for f in families])
        + '<span class="count" id="board-count"></span></div>'
    )


def _summary(document: Mapping[str, Any], config: Mapping[str, Any]) -> str:
    """The header: title, provenance line and counts."""
    rows = [row for row in document["rows"] if isinstance(row, dict)]
    facts = [
        _general(config.get("env_id", "SoftArmShape-v0")),
        f"commit {_general(document.get('commit'))}",
        _general(document.get("created_utc")),
    ]
    counts = [
        (len(rows), "rows"),
        (len({r.get("agent") for r in rows}), "agents"),
        (len({r.get("task") for r in rows}), "tasks"),
        (len(document.get("runs") or []), "runs"),
        (len(config.get("seeds") or []), "evaluation seeds"),
    ]
    return (
        "<header><h1>Soft-arm shape-control leaderboard</h1>"
        f'<p class="sub">{" &middot; ".join(_escape(f) for f in facts)}</p>'
        '<div class="cards">'
        + "".join(
            f'<div class="card"><b>{n}</b><span>{_escape(what)}</span></div>' for n, what in counts
        )
        + "</div></header>"
    )


BOARD_NOTE = (
    "Final tracking error in cm: the interquartile mean (IQM) and its 95 % bootstrap CI "
    "over the row's runs (training or identification seeds) or, for a single-run agent, "
    "over its episodes; the lowest IQM of each task is marked green, ! a diverged episode. "
    "Click a column header to sort, a row to see the runs behind it."
)
GRID_NOTE = (
    "Mean final tracking error in cm after one episode per cell, of agents identified or "
    "trained on the nominal arm, off it; a held-out cell is the mean over the held-out "
    "targets (the worst in brackets), ! a divergence, - no such run. The task and family "
    "filters above apply here too."
)


def board_page(
    board: PageInput,
    page_dir: Path,
    grid: PageInput | None = None,
    embed_figures: bool = False,
    exclude: Sequence[Path] = (),
) -> str:
    """The page's HTML.

    Args:
        board: the ``leaderboard.json`` document and its folder.
        page_dir: the folder the page is written to (figure paths are relative to it).
        grid: the robustness grid's document and its folder, shown as a second table.
        embed_figures: put the figures into the page (base64) instead of linking them.
        exclude: PNGs that are not figures (the page's own screenshot).

    Returns:
        The HTML document, self-contained but for the figures (linked by relative path
        unless ``embed_figures``).
    """
    document = board.document
    config = _mapping(document.get("config"))
    rows = [row for row in document["rows"] if isinstance(row, dict)]
    parts = [
        _summary(document, config),
        '<section id="board-section"><h2>Leaderboard</h2>',
        f'<p class="muted">{_escape(BOARD_NOTE)}</p>',
        _filters(rows, config),
        f'<div class="scroll">{_board_table(document)}</div></section>',
    ]
    figures = _figures(page_figures(board, exclude), page_dir, embed_figures)
    if figures:
        parts.append(f'<section id="figures"><h2>Figures</h2>{figures}</section>')
    records = _record_lists(document)
    if records:
        parts.append(f'<section id="records"><h2>Tables</h2>{records}</section>')
    if grid is not None:
        grid_figures = _figures(page_figures(grid, exclude), page_dir, embed_figures)
        parts += [
            '<section id="robustness"><h2>Robustness grid</h2>',
            f'<p class="muted">{_escape(GRID_NOTE)}</p>',
            '<span class="count" id="grid-count"></span>',
            f'<div class="scroll">{_grid_table(grid.document)}</div>{grid_figures}',
            _provenance(grid.document, "Robustness grid: provenance and configuration"),
            "</section>",
        ]
    parts.append(_provenance(document, "Leaderboard: provenance and configuration"))
    footer = (
        f"{_general(document.get('generated_by', 'generated by softarm leaderboard'))}; "
        "regenerate this page with softarm board-page"
    )
    return _page("Soft-arm shape-control leaderboard", "".join(parts), footer)


def write_board_page(
    path: Path | str,
    board: PageInput,
    grid: PageInput | None = None,
    embed_figures: bool = False,
) -> Path:
    """Write the page to ``path`` atomically and return ``path``. A page's screenshot
    (``<stem>.png`` beside it, ``leaderboard.png`` beside the JSON) is not a figure."""
    path = Path(path)
    shots = [path.with_suffix(".png"), board.folder / Path(PAGE_NAME).with_suffix(".png")]
    page = board_page(board, path.parent, grid, embed_figures, exclude=shots)
    atomic_write_text(path, page)
    return path


def find_chromium() -> str:
    """The Chromium executable on ``PATH`` (``FileNotFoundError`` if there is none)."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise FileNotFoundError(
        f"no Chromium on PATH (looked for {', '.join(CHROMIUM_NAMES)}); on Debian: "
        "apt-get install chromium"
    )


def _chromium(page: Path, fragment: str, *flags: str) -> str:
    """Run headless Chromium on the page (URL fragment ``fragment``), return stdout."""
    url = Path(page).resolve().as_uri() + (f"#{fragment}" if fragment else "")
    with tempfile.TemporaryDirectory(prefix="softarm-chromium-") as profile:
        command = [
            find_chromium(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",  # containers' /dev/shm is often too small
            "--hide-scrollbars",
            "--no-first-run",
            f"--user-data-dir={profile}",
            *flags,
            url,
        ]
        done = subprocess.run(command, capture_output=True, text=True, timeout=180, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"chromium exited with {done.returncode}: {done.stderr[-2000:]}")
    return done.stdout


def rendered_dom(page: Path | str, fragment: str = "") -> str:
    """The page's DOM after its scripts ran (``chromium --dump-dom``), e.g. with the
    fragment ``task=C&sort=final_error_m_iqm`` setting a view."""
    return _chromium(Path(page), fragment, "--dump-dom")


def screenshot_page(
    page: Path | str, png: Path | str, width: int = 1440, height: int = 2400, fragment: str = ""
) -> Path:
    """Screenshot the page's top ``width`` x ``height`` pixels into ``png`` (atomically)."""
    png = Path(png)
    with tempfile.TemporaryDirectory(prefix="softarm-shot-") as folder:
        shot = Path(folder) / "shot.png"
        _chromium(
            Path(page),
            fragment,
            f"--screenshot={shot}",
            f"--window-size={width},{height}",
            "--force-device-scale-factor=1",
        )
        if not shot.is_file():
            raise RuntimeError(f"chromium wrote no screenshot of {page}")
        data = shot.read_bytes()
    atomic_write_bytes(png, lambda handle: handle.write(data))
    return png


PAGE_CSS = """
:root{--fg:#1f2328;--muted:#59636e;--line:#d8dee4;--soft:#f6f8fa;--accent:#0969da;
--best:#1a7f37;--bestbg:#dafbe1}
*{box-sizing:border-box}
body{margin:0;font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",
Arial,sans-serif;color:var(--fg);background:#fff}
main{max-width:1520px;margin:0 auto;padding:28px 32px 40px}
header h1{font-size:26px;font-weight:650;letter-spacing:-.01em;margin:0 0 4px}
.sub{color:var(--muted);margin:0 0 16px}
.cards{display:flex;flex-wrap:wrap;gap:12px}
.card{border:1px solid var(--line);border-radius:8px;background:var(--soft);padding:8px 18px;
min-width:120px}
.card b{display:block;font-size:21px;font-weight:650}
.card span{color:var(--muted);font-size:11.5px;text-transform:uppercase;letter-spacing:.05em}
h2{font-size:19px;font-weight:650;margin:34px 0 8px;padding-bottom:6px;
border-bottom:1px solid var(--line)}
h3{font-size:16px;margin:26px 0 4px}
h4{font-size:13px;margin:0 0 8px}
.muted{color:var(--muted)}
p.muted{max-width:1100px;margin:4px 0 10px}
.filters{display:flex;flex-wrap:wrap;align-items:center;gap:10px 28px;margin:14px 0 10px}
.filter{display:flex;flex-wrap:wrap;align-items:center;gap:6px}
.filter .label{font-weight:600;margin-right:4px}
.chip{font:inherit;color:var(--fg);background:#fff;border:1px solid var(--line);
border-radius:999px;padding:3px 13px;cursor:pointer}
.chip:hover{border-color:var(--accent)}
.chip[aria-pressed=true]{background:var(--accent);border-color:var(--accent);color:#fff}
.count{color:var(--muted);margin-left:auto;font-size:13px}
#grid-count{display:block;text-align:right;margin:-4px 0 6px}
table.grid{font-size:12.5px}
table.grid th,table.grid td{padding:5px 6px}
table.grid thead th{min-width:58px}
.scroll{overflow-x:auto}
table{border-collapse:collapse;width:100%}
table{font-size:13.5px}
th,td{padding:6px 9px;border-bottom:1px solid var(--line);text-align:left;
white-space:nowrap;vertical-align:top}
thead th{background:var(--soft);font-weight:600;border-bottom:2px solid var(--line);
vertical-align:bottom;white-space:normal;line-height:1.25}
table.board thead th{min-width:64px}
table.board thead th.toggle{min-width:0}
.num{text-align:right;font-variant-numeric:tabular-nums}
th button{all:unset;cursor:pointer}
th button:focus-visible{outline:2px solid var(--accent)}
th .arrow::after{content:"\\2195";color:#b6bdc4;margin-left:4px;font-size:11px}
th[aria-sort=ascending] .arrow::after{content:"\\25b2";color:var(--accent)}
th[aria-sort=descending] .arrow::after{content:"\\25bc";color:var(--accent)}
tr.line:hover td{background:#f3f8ff;cursor:pointer}
td.best{color:var(--best);font-weight:650;background:var(--bestbg)}
tr.line:hover td.best{background:#c8f2d0}
.note{color:var(--muted);font-size:12px;font-weight:400}
.dot{display:inline-block;width:9px;height:9px;border-radius:50%;margin-right:7px}
.family{display:inline-block;padding:0 8px;border-radius:999px;font-size:12px;
background:#eef1f4;color:var(--muted)}
.family-rl{background:#fff1e5;color:#953800}
.family-koopman{background:#ddf4ff;color:#0550ae}
.family-other{background:#fbefff;color:#8250df}
.warn{color:#cf222e;font-weight:700}
th.toggle,td.toggle{width:22px;padding-right:0}
td.toggle button{all:unset;cursor:pointer;color:var(--muted);display:inline-block;
transition:transform .12s}
td.toggle button[aria-expanded=true]{transform:rotate(90deg)}
tr.detail>td{background:var(--soft);padding:12px 16px 16px 36px;white-space:normal}
table.runs{width:auto;background:#fff;border:1px solid var(--line)}
table.runs th{background:#fff;font-size:12px;color:var(--muted)}
table.runs td{font-variant-numeric:tabular-nums}
table.plain td{font-variant-numeric:tabular-nums}
dl.fields{display:flex;flex-wrap:wrap;gap:2px 22px;margin:10px 0 0;font-size:12px}
dl.fields dt{display:inline;color:var(--muted)}
dl.fields dd{display:inline;margin:0 0 0 5px}
dl.wide{display:block;font-size:13px}
dl.wide div{margin:6px 0}
pre{background:var(--soft);border-radius:6px;padding:8px 10px;overflow:auto;
max-height:360px;font-size:12px}
code{font:12px ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;background:var(--soft);
padding:1px 5px;border-radius:4px}
.figures{display:grid;grid-template-columns:repeat(auto-fill,minmax(560px,1fr));gap:16px;
margin-top:12px}
figure{margin:0;border:1px solid var(--line);border-radius:8px;padding:10px;background:#fff}
figure img{display:block;width:100%;height:auto}
figcaption{color:var(--muted);font-size:12.5px;margin-top:6px}
details.provenance,details.records{margin-top:12px;border:1px solid var(--line);
border-radius:8px;padding:8px 14px}
details.provenance{margin-top:22px}
details[open]>summary{margin-bottom:8px}
summary{cursor:pointer;font-weight:600}
@media (max-width:1500px){main{padding:20px 16px 32px}table{font-size:13px}
th,td{padding:5px 6px}}
footer{margin-top:36px;padding-top:12px;border-top:1px solid var(--line);color:var(--muted);
font-size:12px}
"""
"""The page's style sheet (inline: the page loads nothing)."""

PAGE_SCRIPT = """
(function () {
  "use strict";
  var state = {task: "all", family: "all"}, sorts = {};
  var tables = Array.prototype.slice.call(document.querySelectorAll("table.board"));
  function prefix(table) { return table.getAttribute("data-prefix") || ""; }
  function readParams() {
    var out = {};
    (location.search.slice(1) + "&" + location.hash.slice(1)).split("&").forEach(
      function (pair) {
        if (!pair) { return; }
        var at = pair.indexOf("="), key = at < 0 ? pair : pair.slice(0, at);
        var value = at < 0 ? "" : pair.slice(at + 1).replace(/[+]/g, " ");
        try { out[decodeURIComponent(key)] = decodeURIComponent(value); } catch (e) {}
      });
    return out;
  }
  function writeParams() {
    var parts = [];
    ["task", "family"].forEach(function (name) {
      if (state[name] !== "all") { parts.push(name + "=" + encodeURIComponent(state[name])); }
    });
    tables.forEach(function (table) {
      var sort = sorts[table.id];
      if (sort) {
        parts.push(prefix(table) + "sort=" + encodeURIComponent(sort.key));
        parts.push(prefix(table) + "order=" + sort.order);
      }
    });
    var hash = parts.join("&");
    if (location.hash.slice(1) !== hash) { location.replace("#" + hash); }
  }
  function choices(name) {
    return Array.prototype.map.call(
      document.querySelectorAll('[data-filter="' + name + '"]'),
      function (button) { return button.getAttribute("data-value"); });
  }
  function applyFilters() {
    tables.forEach(function (table) {
      var shown = 0, bodies = table.tBodies;
      for (var i = 0; i < bodies.length; i++) {
        var body = bodies[i];
        var visible = (state.task === "all" || body.getAttribute("data-task") === state.task) &&
          (state.family === "all" || body.getAttribute("data-family") === state.family);
        body.hidden = !visible;
        if (visible) { shown++; }
      }
      var count = document.getElementById(table.id + "-count");
      if (count) { count.textContent = "showing " + shown + " of " + bodies.length + " rows"; }
    });
    Array.prototype.forEach.call(document.querySelectorAll("[data-filter]"), function (b) {
      var on = state[b.getAttribute("data-filter")] === b.getAttribute("data-value");
      b.setAttribute("aria-pressed", on ? "true" : "false");
    });
  }
  function cellValue(body, index, numeric) {
    var cell = body.rows[0].cells[index], raw = cell ? cell.getAttribute("data-v") : null;
    if (raw === null || raw === "") { return null; }
    if (!numeric) { return raw; }
    var number = parseFloat(raw);
    return isNaN(number) ? null : number;
  }
  function sortTable(table, key, order) {
    var headers = table.tHead.rows[0].cells, index = -1, numeric = false, i;
    for (i = 0; i < headers.length; i++) {
      if (headers[i].getAttribute("data-key") === key) {
        index = i;
        numeric = headers[i].getAttribute("data-type") === "num";
      }
    }
    if (index < 0) { return; }
    var bodies = Array.prototype.slice.call(table.tBodies);
    bodies.sort(function (a, b) {
      var x = cellValue(a, index, numeric), y = cellValue(b, index, numeric), c = 0;
      if (x === null || y === null) {
        if (x !== y) { return x === null ? 1 : -1; }
      } else {
        c = numeric ? x - y : x.localeCompare(y);
        if (order === "desc") { c = -c; }
      }
      return c || a.getAttribute("data-i") - b.getAttribute("data-i");
    });
    bodies.forEach(function (body) { table.appendChild(body); });
    for (i = 0; i < headers.length; i++) {
      var sorted = order === "desc" ? "descending" : "ascending";
      if (headers[i].hasAttribute("aria-sort")) {
        headers[i].setAttribute("aria-sort", i === index ? sorted : "none");
      }
    }
    sorts[table.id] = {key: key, order: order};
  }
  function openRows(names) {
    Array.prototype.forEach.call(document.querySelectorAll("tbody.entry"), function (body) {
      var detail = body.querySelector("tr.detail"), toggle = body.querySelector("td.toggle button");
      var name = body.getAttribute("data-task") + ":" + body.getAttribute("data-agent");
      if (detail && names.indexOf(name) >= 0) {
        detail.hidden = false;
        if (toggle) { toggle.setAttribute("aria-expanded", "true"); }
      }
    });
  }
  function apply() {
    var params = readParams();
    if (params.open) { openRows(params.open.split(",")); }
    ["task", "family"].forEach(function (name) {
      var value = params[name];
      state[name] = value && choices(name).indexOf(value) >= 0 ? value : "all";
    });
    tables.forEach(function (table) {
      var key = params[prefix(table) + "sort"];
      if (key) {
        sortTable(table, key, params[prefix(table) + "order"] === "desc" ? "desc" : "asc");
      }
    });
    applyFilters();
  }
  document.addEventListener("click", function (event) {
    var target = event.target;
    if (!target.closest) { return; }
    var chip = target.closest("[data-filter]");
    if (chip) {
      state[chip.getAttribute("data-filter")] = chip.getAttribute("data-value");
      applyFilters();
      writeParams();
      return;
    }
    var header = target.closest("th[data-key]");
    if (header) {
      var table = header.closest("table"), key = header.getAttribute("data-key");
      var now = sorts[table.id];
      sortTable(table, key, now && now.key === key && now.order === "asc" ? "desc" : "asc");
      writeParams();
      return;
    }
    var line = target.closest("tr.line");
    var detail = line && line.nextElementSibling;
    if (detail && detail.classList.contains("detail")) {
      detail.hidden = !detail.hidden;
      var toggle = line.querySelector("td.toggle button");
      if (toggle) { toggle.setAttribute("aria-expanded", detail.hidden ? "false" : "true"); }
    }
  });
  window.addEventListener("hashchange", apply);
  apply();
})();
"""
"""The page's script: filters, sort, the runs under a row and the URL fragment."""

CONTENT_POLICY = (
    "default-src 'none'; img-src 'self' file: data:; style-src 'unsafe-inline'; "
    "script-src 'unsafe-inline'"
)
"""The page's Content-Security-Policy: it loads nothing but its figures."""


def _page(title: str, body: str, footer: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<meta http-equiv="Content-Security-Policy" content="{CONTENT_POLICY}">'
        f"<title>{_escape(title)}</title><style>{PAGE_CSS}</style></head>\n"
        f"<body><main>{body}<footer>{_escape(footer)}</footer></main>"
        f"<script>{PAGE_SCRIPT}</script></body></html>\n"
    )
