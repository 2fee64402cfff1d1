"""The suite's one Markdown table formatter.

Every table the suite writes (leaderboard, robustness grid, reproduction report,
benchmarks) goes through :func:`markdown_table`, so they share one layout::

    | task | final error (cm) |
    |---|---:|
    | C | 0.53 |

Cells are written as given (``str(cell)``; format numbers before; an empty cell is one
space), one row a line, with no padding: the files stay diff-friendly, and a changed
number changes one line.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

Align = Literal["left", "right", "center"]
ALIGN_RULES: dict[str, str] = {"left": "---", "right": "---:", "center": ":---:"}
"""The delimiter-row cell of each alignment (GitHub-flavoured Markdown)."""


def markdown_table(
    headers: Sequence[str],
    rows: Sequence[Sequence[object]],
    align: Sequence[Align | str] | None = None,
) -> str:
    """A Markdown table of ``rows`` under ``headers``, without a trailing newline.

    Args:
        headers: column titles.
        rows: one sequence of cells per row, as many as ``headers``; each cell is
            written as ``str(cell)`` (a ``|`` inside a cell is escaped).
        align: ``"left"``, ``"right"`` or ``"center"`` per column (default every
            column left).

    Raises:
        ValueError: a row or ``align`` has another length than ``headers``, or an
            alignment is not one of the three.
    """
    n = len(headers)
    if n == 0:
        raise ValueError("a table needs at least one column")
    alignment = list(align) if align is not None else ["left"] * n
    if len(alignment) != n:
        raise ValueError(f"align has {len(alignment)} entries for {n} columns")
    bad = sorted({a for a in alignment if a not in ALIGN_RULES})
    if bad:
        raise ValueError(f"align must be one of {list(ALIGN_RULES)}, got {bad}")
    lines = [_line(headers), "|" + "|".join(ALIGN_RULES[a] for a in alignment) + "|"]
    for number, row in enumerate(rows):
        if len(row) != n:
            raise ValueError(f"row {number} has {len(row)} cells for {n} columns: {list(row)}")
        lines.append(_line(row))
    return "\n".join(lines)


def _line(cells: Sequence[object]) -> str:
    texts = (str(cell).replace("|", "\\|") for cell in cells)
    return "|" + "|".join(f" {text} " if text else " " for text in texts) + "|"
