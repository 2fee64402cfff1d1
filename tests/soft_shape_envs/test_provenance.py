"""Atomic writes: whole files only, with the permissions a plain ``open`` gives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from soft_shape_envs.provenance import atomic_write_bytes, atomic_write_text


def test_an_atomic_write_has_the_permissions_of_a_plain_open(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "results.md", "table\n")
        (tmp_path / "plain.md").write_text("table\n")
    finally:
        os.umask(previous)
    mode = (tmp_path / "results.md").stat().st_mode & 0o777
    assert mode == (tmp_path / "plain.md").stat().st_mode & 0o777 == 0o644


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "model.npz"
    atomic_write_text(target, "old")

    def fail(handle: object) -> None:
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write_bytes(target, fail)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.npz"]
