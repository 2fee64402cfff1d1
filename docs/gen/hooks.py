"""MkDocs hooks (``hooks:`` in ``mkdocs.yml``): the generator runs inside the build.

- :func:`on_config` adds the optional pages that exist to the nav (:data:`OPTIONAL_PAGES`),
  so the nav never names a missing file and a new page is one line here or in
  ``mkdocs.yml``;
- :func:`on_files` makes the committed figures and pages of ``results/`` part of the
  site, under the same paths (``results/letters.png``), so pages show them without a copy;
- :func:`on_page_markdown` expands each page's macros (``docs/gen/macros.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from macros import ROOT, MacroError, expand  # noqa: E402

RESULTS_ASSETS = (".png", ".gif", ".svg", ".html", ".css", ".js")
"""Files of ``results/`` the site serves (figures, the leaderboard's HTML page)."""
OPTIONAL_PAGES: tuple[tuple[str, str, str], ...] = (
    # (nav section, title, page under docs/): added when the page exists
    ("Benchmark", "Benchmark protocol", "protocol.md"),
    ("Koopman-MPC", "Fastest admissible actuation", "limit.md"),
)


def on_config(config: Any) -> Any:
    """Append each existing optional page to its nav section (once)."""
    docs = Path(config["docs_dir"])
    nav = config["nav"]
    listed = _pages(nav)
    for section, title, page in OPTIONAL_PAGES:
        if not (docs / page).is_file() or page in listed:
            continue
        entries = next((e[section] for e in nav if isinstance(e, dict) and section in e), None)
        if entries is None:
            entries = []
            nav.insert(len(nav) - 1, {section: entries})
        entries.append({title: page})
    return config


def _pages(nav: Any) -> set[str]:
    if isinstance(nav, str):
        return {nav}
    if isinstance(nav, dict):
        return set().union(*(_pages(v) for v in nav.values()))
    return set().union(*(_pages(v) for v in nav)) if nav else set()


def on_files(files: Any, config: Any) -> Any:
    """Add ``results/**`` figures and HTML pages to the site as static files."""
    from mkdocs.structure.files import File

    for path in sorted((ROOT / "results").rglob("*")):
        if path.suffix not in RESULTS_ASSETS or "cells" in path.parts:
            continue
        uri = path.relative_to(ROOT).as_posix()
        if files.get_file_from_path(uri) is None:
            files.append(File(uri, str(ROOT), config["site_dir"], config["use_directory_urls"]))
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """The page with its macros expanded (a bad macro fails the build, naming it)."""
    from mkdocs.exceptions import PluginError

    try:
        return expand(markdown, page.file.src_uri)
    except MacroError as error:
        raise PluginError(str(error)) from None
