"""The one Markdown table formatter."""

from __future__ import annotations

import pytest

from soft_shape_envs.tables import markdown_table


def test_markdown_table_writes_headers_delimiters_and_rows() -> None:
    table = markdown_table(
        ["task", "error (cm)", "note"],
        [["C", f"{0.5312:.2f}", ""], ["S", 12, "a|b"]],
        align=["left", "right", "center"],
    )
    assert table.splitlines() == [
        "| task | error (cm) | note |",
        "|---|---:|:---:|",
        "| C | 0.53 | |",
        "| S | 12 | a\\|b |",
    ]
    assert markdown_table(["a"], []) == "| a |\n|---|"


def test_markdown_table_refuses_ragged_rows_and_unknown_alignments() -> None:
    with pytest.raises(ValueError, match=r"row 1 has 1 cells for 2 columns"):
        markdown_table(["a", "b"], [[1, 2], [3]])
    with pytest.raises(ValueError, match="align has 1 entries for 2 columns"):
        markdown_table(["a", "b"], [], align=["left"])
    with pytest.raises(ValueError, match="align must be one of"):
        markdown_table(["a"], [], align=["middle"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="at least one column"):
        markdown_table([], [])
