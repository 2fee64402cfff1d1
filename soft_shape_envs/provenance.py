"""Provenance of the files the project writes: commit, package versions, atomic writes.

The bottom of the import graph (standard library and numpy only), so every layer can
record where a result came from without pulling a heavier dependency: the leaderboard's
tables need no torch to say which commit made them.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import tempfile
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

RESULT_PACKAGES = (
    "soft-shape-envs",
    "stable-baselines3",
    "torch",
    "gymnasium",
    "numpy",
    "pyelastica",
)
"""Packages a published result depends on (``package_versions``' default)."""


def git_commit(directory: Path | str | None = None) -> str:
    """Short commit of the source tree, ``-dirty`` if tracked files changed.

    Args:
        directory: inside the repository (default: this package's folder).

    Returns:
        e.g. ``"f08bbd6"`` or ``"f08bbd6-dirty"``; ``"unknown"`` outside a git checkout.
    """
    root = Path(directory) if directory is not None else Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=root, check=False)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("-dirty" if dirty.returncode else "")


def package_versions(
    names: Sequence[str] = RESULT_PACKAGES, missing: str = "not installed"
) -> dict[str, str]:
    """Versions of Python and of ``names`` (``missing`` for a package not installed)."""
    versions = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = missing
    return versions


def json_ready(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into JSON types (recursively)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _umask() -> int:
    """The process's umask (read by setting it, then put back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path | str, write: Callable[[Any], object]) -> None:
    """Call ``write(file_object)`` on a temporary file beside ``path``, then rename.

    A reader sees the old file or the complete new one, never a partial write. The file
    gets the permissions ``open`` would give it (0666 less the umask), not the
    temporary file's private 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o666 & ~_umask())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, lambda handle: handle.write(text.encode("utf-8")))


def write_json(
    path: Path | str, document: Mapping[str, Any], indent: int = 2, sort_keys: bool = False
) -> None:
    """Write ``document`` as JSON (numpy values converted, NaN allowed), atomically."""
    text = json.dumps(
        json_ready(document), indent=indent, sort_keys=sort_keys, allow_nan=True, default=float
    )
    atomic_write_text(path, text + "\n")
