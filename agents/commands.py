"""Model subcommands of ``softarm`` (fit, validate, evaluate, reproduce)."""

from __future__ import annotations

from typing import Any


def register(sub: Any) -> None:
    """Add the model subcommands to the ``softarm`` parser."""
