"""RL Zoo's value syntax, read without ``eval``.

RL Zoo writes a few hyperparameters as Python expressions (``policy_kwargs:
"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``, ``replay_buffer_class:
HerReplayBuffer``, ``--hyperparams learning_rate:0.001``) and ``eval``s them. This module
reads the same text as data: literals (numbers, strings, ``True``/``False``/``None``,
lists, tuples, dicts), ``dict(key=value, ...)``, and dotted names (``nn.Tanh``,
``HerReplayBuffer``), which stay :class:`Name` objects for the caller to resolve against
a short table. Anything else (a call, an operator, a comprehension) is a ``ValueError``.
It also writes values back in that syntax (:func:`expression`), for files RL Zoo reads.

Needs no torch.
"""

from __future__ import annotations

import ast
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any


@dataclasses.dataclass(frozen=True)
class Name:
    """A dotted name in an expression (``nn.Tanh``, ``HerReplayBuffer``), unresolved."""

    dotted: str

    @property
    def last(self) -> str:
        """The name's last part (``Tanh`` of ``th.nn.Tanh``)."""
        return self.dotted.rsplit(".", 1)[-1]


def parse_expression(text: str, source: str = "value") -> Any:
    """The value of RL Zoo expression ``text`` (see the module docstring).

    Raises:
        ValueError: ``text`` is not such an expression (the message quotes it).
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise ValueError(f"{source}: not an RL Zoo expression: {text!r} ({error.msg})") from None
    return _value(tree.body, text, source)


def _value(node: ast.AST, text: str, source: str) -> Any:
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _value(node.operand, text, source)
        if isinstance(operand, int | float) and not isinstance(operand, bool):
            return -operand if isinstance(node.op, ast.USub) else operand
    elif isinstance(node, ast.List | ast.Tuple):
        items = [_value(item, text, source) for item in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    elif isinstance(node, ast.Dict) and all(key is not None for key in node.keys):
        return {
            _value(key, text, source): _value(value, text, source)
            for key, value in zip(node.keys, node.values, strict=True)
            if key is not None
        }
    elif isinstance(node, ast.Call) and _dotted(node.func) == "dict" and not node.args:
        if all(keyword.arg is not None for keyword in node.keywords):
            return {str(k.arg): _value(k.value, text, source) for k in node.keywords}
    elif isinstance(node, ast.Name | ast.Attribute) and _dotted(node) is not None:
        dotted = _dotted(node)
        assert dotted is not None
        return Name(dotted)
    raise ValueError(
        f"{source}: {text!r} holds {ast.unparse(node)!r}, which softarm does not evaluate "
        "(literals, dict(...), lists and dotted names such as nn.Tanh only)"
    )


def _dotted(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        parent = _dotted(node.value)
        return None if parent is None else f"{parent}.{node.attr}"
    return None


def parse_override(item: str) -> tuple[str, Any]:
    """One ``--hyperparams`` override, ``KEY=VALUE`` or RL Zoo's ``KEY:VALUE``.

    The value is read as RL Zoo reads it (a Python expression, here without ``eval``);
    a value that is no expression is kept as a string, so ``learning_rate=lin_3e-4`` and
    ``ent_coef=auto`` need no quotes, and so is one that names a class
    (``policy_kwargs=dict(activation_fn=nn.ReLU)``), as an RL Zoo file writes it.

    Raises:
        ValueError: no ``=`` or ``:`` after a key.
    """
    cut = min((i for i in (item.find("="), item.find(":")) if i > 0), default=-1)
    key, text = item[:cut].strip(), item[cut + 1 :].strip()
    if cut < 0 or not key.isidentifier():
        raise ValueError(
            f"--hyperparams: {item!r} is no KEY=VALUE override (e.g. learning_rate=1.0e-4, "
            "policy_kwargs='dict(net_arch=[64, 64])')"
        )
    try:
        value = parse_expression(text, f"--hyperparams {key}")
    except ValueError:
        value = text
    # a value naming a class (nn.ReLU, HerReplayBuffer) stays text, as in an RL Zoo file
    return key, text if _names_a_class(value) else value


def _names_a_class(value: Any) -> bool:
    if isinstance(value, Name):
        return True
    if isinstance(value, Mapping):
        return any(_names_a_class(item) for item in value.values())
    if isinstance(value, list | tuple):
        return any(_names_a_class(item) for item in value)
    return False


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``--hyperparams KEY=VALUE ...`` as a mapping (see :func:`parse_override`)."""
    return dict(parse_override(item) for item in items)


def expression(value: Any) -> str:
    """``value`` written in RL Zoo's syntax (dicts as ``dict(...)``, :class:`Name` bare)."""
    if isinstance(value, Name):
        return value.dotted
    if isinstance(value, Mapping):
        if all(isinstance(key, str) and key.isidentifier() for key in value):
            return "dict(" + ", ".join(f"{k}={expression(v)}" for k, v in value.items()) + ")"
        return "{" + ", ".join(f"{k!r}: {expression(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(expression(item) for item in value) + "]"
    if isinstance(value, tuple):
        return (
            "("
            + ", ".join(expression(item) for item in value)
            + ("," if len(value) == 1 else "")
            + ")"
        )
    return repr(value)
