"""Plugins: user modules that extend the suite through its public registries.

A plugin is a plain module that, when imported, calls the registries
(``soft_shape_envs.register_task``, ``agents.koopman.lifts.register_lift``,
``agents.registry.register_agent``, ``agents.mpc.qp.register_solver``). It reaches the
suite in one of two ways:

- an installed package declares an entry point in the group :data:`PLUGIN_GROUP`
  (``pyproject.toml``: ``[project.entry-points."soft_shape_envs.plugins"]`` with
  ``my_tasks = "my_package.tasks"``); every such entry point is imported once per
  process;
- ``softarm --plugin MODULE`` (repeatable) names a module on the Python path.

``softarm`` calls :func:`load_plugins` before it builds its parser, so a registered
task, lift, agent or solver is a valid choice of every command. An entry point may
also name a function (``"my_package.tasks:register"``): it is called with no
arguments after its module is imported.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from importlib import metadata

PLUGIN_GROUP = "soft_shape_envs.plugins"
"""The entry-point group an installed plugin package declares."""

_ENTRY_POINTS_LOADED: list[str] = []
"""The entry points' module names, once :func:`load_plugins` has imported them."""
_entry_points_done = False


class PluginError(ImportError):
    """A plugin module (or entry point) failed to import or to register."""


def load_plugins(modules: Sequence[str] = ()) -> list[str]:
    """Import every entry point of :data:`PLUGIN_GROUP` (once per process), then ``modules``.

    Args:
        modules: importable module names (``softarm --plugin``), in order.

    Returns:
        The names loaded: the entry points' targets (``module`` or ``module:function``),
        then ``modules``.

    Raises:
        PluginError: a module failed to import (or an entry point's function raised);
            the message names the module and the original error, which is chained.
    """
    global _entry_points_done
    if not _entry_points_done:
        # set first: a plugin that itself calls load_plugins() must not recurse
        _entry_points_done = True
        for entry_point in metadata.entry_points(group=PLUGIN_GROUP):
            _load_entry_point(entry_point)
            _ENTRY_POINTS_LOADED.append(entry_point.value)
    for name in modules:
        _import(name, "--plugin")
    return [*_ENTRY_POINTS_LOADED, *modules]


def _load_entry_point(entry_point: metadata.EntryPoint) -> None:
    where = f"entry point {entry_point.name!r} of group {PLUGIN_GROUP!r}"
    _import(entry_point.module, where)
    if entry_point.attr is None:
        return
    try:
        entry_point.load()()
    except Exception as error:
        raise PluginError(
            f"plugin {entry_point.value!r} ({where}) failed: {type(error).__name__}: {error}"
        ) from error


def _import(name: str, where: str) -> None:
    try:
        importlib.import_module(name)
    except Exception as error:
        raise PluginError(
            f"plugin module {name!r} ({where}) failed to import: {type(error).__name__}: {error}"
        ) from error
