"""The built site in headless Chromium: screenshots and the DOM after scripts ran.

    python docs/gen/browser.py site docs/screenshots   # refresh the committed screenshots

``tests/test_docs.py`` uses the same functions on a site it builds.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

WINDOW = (1400, 1800)
"""Browser window [px] of the screenshots: wide enough for the results tables."""
SCREENSHOTS = {"home.png": "index.html", "environments.png": "environments.html"}
"""The committed screenshots (``docs/screenshots/``) and the pages they show."""


def chromium() -> str | None:
    """The Chromium executable, or None if it is not installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _run(page: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    executable = chromium()
    if executable is None:
        raise FileNotFoundError("chromium is not installed (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [
                executable,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--user-data-dir={profile}",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                *flags,
                page.resolve().as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )


def screenshot(page: Path, png: Path) -> Path:
    """A PNG of ``page`` (a built HTML file, opened from disk) as Chromium draws it."""
    _run(page, f"--screenshot={png.resolve()}")
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot of {page}")
    return png


def dump_dom(page: Path) -> str:
    """The DOM of ``page`` after its scripts ran, serialised as HTML."""
    return _run(page, "--dump-dom", "--virtual-time-budget=3000").stdout


class ContentParser(HTMLParser):
    """The images and tables inside the page's article (the content, not the theme)."""

    def __init__(self) -> None:
        super().__init__()
        self.depth = 0
        self.images: list[str] = []
        self.tables = 0
        self.rows = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "article":
            self.depth += 1
        if not self.depth:
            return
        if tag == "img":
            self.images.append(dict(attrs).get("src") or "")
        elif tag == "table":
            self.tables += 1
        elif tag == "tr":
            self.rows += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "article":
            self.depth -= 1


def content(html: str) -> ContentParser:
    """Parse ``html``; the result's ``images``, ``tables`` and ``rows`` are the article's."""
    parser = ContentParser()
    parser.feed(html)
    return parser


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("site", type=Path, help="a built site (make docs: site/)")
    parser.add_argument("out", type=Path, help="where the PNGs go")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, page in SCREENSHOTS.items():
        print(screenshot(args.site / page, args.out / name))


if __name__ == "__main__":
    main()
