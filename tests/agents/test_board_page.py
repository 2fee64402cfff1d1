"""The leaderboard page: built from the JSON documents, escaped, robust to missing and
new fields, and (in headless Chromium) showing every row with its numbers, filtered and
sorted by the URL fragment."""

from __future__ import annotations

import html
import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.cli import main
from agents.experiments.board_page import (
    PageInput,
    agent_family,
    board_page,
    read_page_input,
    rendered_dom,
    screenshot_page,
    write_board_page,
)

ROOT = Path(__file__).resolve().parents[2]
BOARD_JSON = ROOT / "results" / "leaderboard" / "leaderboard.json"
GRID_JSON = ROOT / "results" / "robustness" / "robustness.json"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

needs_chromium = pytest.mark.skipif(
    not any(shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")),
    reason="headless Chromium is not installed (Debian: apt-get install chromium; .ci/run "
    "installs it)",
)


CLICKS = """
document.querySelector('[data-filter="task"][data-value="S"]').click();
var sort = document.querySelector('#board th[data-key="final_error_m_iqm"] button');
sort.click();
sort.click();
document.querySelector("#board tbody.entry:not([hidden]) tr.line td:nth-child(3)").click();
var out = document.createElement("span");
out.className = "count";
out.id = "clicked";
out.textContent = location.hash;
document.body.appendChild(out);
"""
"""A user's clicks: the task S, the final-error header twice, the first visible line."""


class Entries(HTMLParser):
    """The ``<tbody class="entry">`` s of each sortable table, in document order: their
    data attributes, whether hidden, their line's cell texts and their runs' text."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[dict[str, Any]]] = {}
        self.headers: dict[str, dict[str, str]] = {}
        self.pressed: list[tuple[str, str]] = []
        self.counts: dict[str, str] = {}
        self._table = ""
        self._entry: dict[str, Any] | None = None
        self._part = ""
        self._count = ""
        self._nested = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "table" and a.get("id"):
            self._table = a["id"]
            self.tables[self._table], self.headers[self._table] = [], {}
        elif tag == "th" and "data-key" in a:
            self.headers[self._table][a["data-key"]] = a.get("aria-sort", "")
        elif tag == "tbody" and "entry" in a.get("class", "").split():
            self._entry = {**a, "hidden": "hidden" in a, "cells": [], "detail": ""}
            self.tables[self._table].append(self._entry)
        elif tag == "tbody" and self._entry is not None:
            self._nested += 1  # a run table inside the entry's detail
        elif tag == "tr" and self._entry is not None and a.get("class") in ("line", "detail"):
            self._part = a["class"]  # the rows of a run table inside a detail are not parts
            if self._part == "detail":
                self._entry["detail_hidden"] = "hidden" in a
        elif tag == "td" and self._entry is not None and self._part == "line":
            self._entry["cells"].append("")
        elif tag == "button" and a.get("aria-pressed") == "true":
            self.pressed.append((a["data-filter"], a["data-value"]))
        elif tag == "span" and a.get("class") == "count":
            self._count = a["id"]

    def handle_endtag(self, tag: str) -> None:
        if tag == "tbody" and self._nested:
            self._nested -= 1
        elif tag == "tbody":
            self._entry = None
        elif tag == "span":
            self._count = ""

    def handle_data(self, data: str) -> None:
        if self._count:
            self.counts[self._count] = self.counts.get(self._count, "") + data
        if self._entry is None:
            return
        if self._part == "line" and self._entry["cells"]:
            self._entry["cells"][-1] += data
        elif self._part == "detail":
            self._entry["detail"] += data


def parse(page: str) -> Entries:
    parser = Entries()
    parser.feed(page)
    return parser


def board_columns(parsed: Entries) -> list[str]:
    return ["toggle", *parsed.headers["board"]]


def cells(entry: dict[str, Any], parsed: Entries) -> dict[str, str]:
    texts = [" ".join(c.split()) for c in entry["cells"]]
    return dict(zip(board_columns(parsed), texts, strict=True))


def cm(value: float) -> str:
    return f"{value * 100:.2f}"


def test_agent_families_come_from_the_field_else_the_registry() -> None:
    names = {
        "ppo": "rl",
        "sac": "rl",
        "td3": "rl",
        "koopman-mpc-strain-adaptive": "koopman",
        "distilled": "distilled",
        "zero": "baseline",
        "random": "baseline",
        "my-plugin": "other",
        "sac-her": "other",  # not registered: no guess from the name
    }
    assert {name: agent_family({"agent": name}) for name in names} == names
    assert agent_family({"agent": "my-plugin", "family": "rl"}) == "rl"


def test_the_page_escapes_plugin_names_and_shows_missing_and_new_fields(tmp_path: Path) -> None:
    hostile = '<img src=x onerror="alert(1)">'
    document = {
        "format": "softarm-leaderboard",
        "config": {"tasks": ["C"], "seeds": [0]},
        "rows": [
            {"task": "C", "agent": hostile, "final_error_m_iqm": 0.0123, "caveat": "3 runs"},
            {"task": "C", "agent": "ppo", "family": "koopman", "runs": 5, "episodes": 5},
        ],
        "runs": [
            {"task": "C", "agent": hostile, "run": "</td><script>x()</script>", "ident_seed": 7}
        ],
        "new_records": [{"task": "C", "gap_m": 0.5}],
    }
    page = board_page(PageInput(document, tmp_path), tmp_path)
    assert hostile not in page and "<script>x()" not in page
    assert html.escape(hostile) in page and html.escape("</td><script>x()</script>") in page
    parsed = parse(page)
    [plugin, ppo] = parsed.tables["board"]
    assert plugin["data-family"] == "other" and plugin["data-agent"] == hostile
    assert ppo["data-family"] == "koopman"  # the row's own family field wins
    row = cells(plugin, parsed)
    assert row["final_error_m_iqm"] == "1.23" and row["final_error_m"] == "n/a \u00b1 n/a"
    assert row["time_to_1cm_s"] == "n/a" and cells(ppo, parsed)["runs"] == "5 \u00d7 1"
    assert "caveat" in plugin["detail"] and "3 runs" in plugin["detail"]  # a new field
    assert "ident seed" in plugin["detail"] and "7" in plugin["detail"]  # a new run field
    assert "gap (cm)" in page and "50.00" in page  # a new list of records, metres in cm
    # nothing to fetch: no stylesheet link, no script or image from elsewhere
    assert not re.search(r"<link|(src|href)=\"(https?:)?//", page)


def test_the_figures_are_the_pngs_beside_the_json_and_those_it_names(tmp_path: Path) -> None:
    folder = tmp_path / "board"
    (folder / "sub").mkdir(parents=True)
    for name in ("learning_curves.png", "final_error.png", "zz_new.png", "leaderboard.png"):
        (folder / name).write_bytes(PNG_MAGIC)
    (folder / "sub" / "performance_profile.png").write_bytes(PNG_MAGIC)
    document = {"rows": [], "figures": {"profile": "sub/performance_profile.png"}}
    page_path = write_board_page(
        tmp_path / "site" / "leaderboard.html", PageInput(document, folder)
    )
    sources = re.findall(r'<img src="([^"]+)"', page_path.read_text())
    assert sources == [  # known ones first; the page's own screenshot is not a figure
        "../board/final_error.png",
        "../board/sub/performance_profile.png",
        "../board/learning_curves.png",
        "../board/zz_new.png",
    ]
    (tmp_path / "site" / "leaderboard.png").write_bytes(PNG_MAGIC)
    write_board_page(tmp_path / "site" / "leaderboard.html", PageInput(document, folder))
    assert "leaderboard.png" not in (tmp_path / "site" / "leaderboard.html").read_text()
    embedded = write_board_page(tmp_path / "e.html", PageInput(document, folder), None, True)
    assert embedded.read_text().count('<img src="data:image/png;base64,iVBORw0KGgo') == 4


def test_a_document_of_another_kind_is_refused_with_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'softarm-robustness' document, expected 'softarm-lea"):
        read_page_input(GRID_JSON, "softarm-leaderboard")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="broken.json is not JSON"):
        read_page_input(tmp_path / "broken.json", "softarm-leaderboard")
    grid = {"rows": [], "config": {"agents": [], "tasks": []}}
    board = PageInput({"rows": []}, tmp_path)
    with pytest.raises(ValueError, match="no config.perturbations"):
        board_page(board, tmp_path, grid=PageInput(grid, tmp_path))


def test_board_page_command_rebuilds_the_page_from_the_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "page.html"
    args = ["board-page", str(BOARD_JSON), "--robustness", str(GRID_JSON), "--out", str(out)]
    assert main(args) == 0
    assert f"page -> {out}" in capsys.readouterr().out
    parsed = parse(out.read_text())
    assert len(parsed.tables["board"]) == len(json.loads(BOARD_JSON.read_text())["rows"])
    assert main(["board-page", str(GRID_JSON)]) == 2
    assert "expected 'softarm-leaderboard'" in capsys.readouterr().err


def test_the_committed_page_is_the_one_the_committed_json_gives() -> None:
    committed = BOARD_JSON.with_suffix(".html")
    rebuilt = board_page(
        read_page_input(BOARD_JSON, "softarm-leaderboard"),
        committed.parent,
        read_page_input(GRID_JSON, "softarm-robustness"),
        exclude=[committed.with_suffix(".png")],
    )
    assert committed.read_text() == rebuilt, (
        "results/leaderboard/leaderboard.html is stale; rebuild it with softarm board-page "
        "results/leaderboard/leaderboard.json --robustness results/robustness/robustness.json"
    )
    assert BOARD_JSON.with_suffix(".png").read_bytes().startswith(PNG_MAGIC)  # its screenshot


def test_leaderboard_refuses_a_robustness_file_before_evaluating(tmp_path: Path, capsys) -> None:
    out = tmp_path / "board"
    argv = ["leaderboard", "--out", str(out), "--agent", "zero", "--tasks", "C"]
    assert main([*argv, "--robustness", str(BOARD_JSON)]) == 2
    assert "expected 'softarm-robustness'" in capsys.readouterr().err
    assert not out.exists()  # nothing evaluated, nothing written


@needs_chromium
def test_the_page_in_chromium_shows_every_row_filters_sorts_and_renders(tmp_path: Path) -> None:
    board = json.loads(BOARD_JSON.read_text())
    page = write_board_page(
        tmp_path / "leaderboard.html",
        read_page_input(BOARD_JSON, "softarm-leaderboard"),
        read_page_input(GRID_JSON, "softarm-robustness"),
    )
    parsed = parse(rendered_dom(page))
    entries = parsed.tables["board"]
    assert [(e["data-task"], e["data-agent"]) for e in entries] == [
        (r["task"], r["agent"]) for r in board["rows"]
    ]
    assert not any(e["hidden"] for e in entries) and all(e["detail_hidden"] for e in entries)
    assert parsed.counts["board-count"] == f"showing {len(entries)} of {len(entries)} rows"
    for row, entry in zip(board["rows"], entries, strict=True):
        shown = cells(entry, parsed)
        low, high = cm(row["final_error_m_ci_low"]), cm(row["final_error_m_ci_high"])
        assert shown["final_error_m_iqm"].startswith(f"{cm(row['final_error_m_iqm'])} ")
        assert shown["final_error_m_iqm"].endswith(f"[{low}, {high}]")
        mean, std = cm(row["final_error_m"]), cm(row["final_error_m_std"])
        assert shown["final_error_m"] == f"{mean} \u00b1 {std}"
        assert shown["runs"] == f"{row['runs']} \u00d7 {row['episodes'] // row['runs']}"
        runs = [r for r in board["runs"] if (r["task"], r["agent"]) == (row["task"], row["agent"])]
        assert len(runs) == row["runs"] and f"{len(runs)} run" in entry["detail"]
        for run in runs:  # every run behind the row: its final error and source
            assert cm(run["summary"]["final_error_m"]) in entry["detail"]
            assert str(run["source"] or "n/a") in entry["detail"]
    grid_tasks = {e["data-task"] for e in parsed.tables["grid"]}
    assert grid_tasks == {"tip", "C", "S", "U", "heldout"}

    view = (
        "task=C&family=koopman&sort=final_error_m_iqm&order=desc&grid-sort=nominal"
        "&open=C:koopman-mpc-strain"
    )
    parsed = parse(rendered_dom(page, view))
    visible = [e for e in parsed.tables["board"] if not e["hidden"]]
    expected = sorted(
        (r for r in board["rows"] if r["task"] == "C" and r["family"] == "koopman"),
        key=lambda r: -r["final_error_m_iqm"],
    )
    assert len(expected) >= 2
    assert [e["data-agent"] for e in visible] == [r["agent"] for r in expected]
    assert parsed.headers["board"]["final_error_m_iqm"] == "descending"
    assert parsed.counts["board-count"] == f"showing {len(expected)} of {len(board['rows'])} rows"
    assert sorted(parsed.pressed) == [("family", "koopman"), ("task", "C")]
    opened = [e["data-agent"] != "koopman-mpc-strain" for e in visible]
    assert [e["detail_hidden"] for e in visible] == opened  # open=C:koopman-mpc-strain
    grid = [e for e in parsed.tables["grid"] if not e["hidden"]]
    assert {(e["data-task"], e["data-family"]) for e in grid} == {("C", "koopman")}
    nominal = [float(e["cells"][2]) for e in grid]
    assert nominal == sorted(nominal) and parsed.headers["grid"]["nominal"] == "ascending"

    parsed = parse(rendered_dom(page, "sort=time_to_1cm_s"))  # ascending, "never" last
    times = [cells(e, parsed)["time_to_1cm_s"] for e in parsed.tables["board"]]
    reached = [float(t) for t in times if t != "never"]
    assert reached == sorted(reached) and times[len(reached) :] == ["never"] * (
        len(times) - len(reached)
    )

    clicks = tmp_path / "clicked.html"  # the page, then a script that clicks as a user would
    clicks.write_text(page.read_text().replace("</body>", f"<script>{CLICKS}</script></body>"))
    parsed = parse(rendered_dom(clicks))
    visible = [e for e in parsed.tables["board"] if not e["hidden"]]
    iqms = [r["final_error_m_iqm"] for r in board["rows"] if r["task"] == "S"]
    assert {e["data-task"] for e in visible} == {"S"} and len(visible) == len(iqms)
    shown = [float(cells(e, parsed)["final_error_m_iqm"].split()[0]) for e in visible]
    assert shown == sorted((round(v * 100, 2) for v in iqms), reverse=True)  # clicked twice
    assert [e["detail_hidden"] for e in visible] == [False] + [True] * (len(visible) - 1)
    assert parsed.counts["clicked"] == "#task=S&sort=final_error_m_iqm&order=desc"

    shot = screenshot_page(page, tmp_path / "shot.png", width=1200, height=900)
    from PIL import Image

    with Image.open(shot) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=float)
    assert pixels.shape == (900, 1200, 3)
    assert pixels.std() > 20  # text, table lines and figures, not a blank page
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100
