"""``python -m agents.cli``: the same as ``softarm``."""

from agents.cli import main

raise SystemExit(main())
