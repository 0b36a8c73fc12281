"""Command-line flags generated from the frozen config dataclasses (STYLE.md #3): each field
becomes `--section.field`, its attribute docstring becomes the flag's help text."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
from functools import cache
from typing import Any

from pia.pipeline.checks import optional_kind, tuple_arity

_BOOLS = {"true": True, "false": False, "1": True, "0": False, "on": True, "off": False}


def parse_bool(text: str) -> bool | str:
    """'true' / 'false' (also 1/0, on/off, any case) -> bool; anything else is returned as
    given, so that validation refuses it naming the flag, like every other bad value."""
    return _BOOLS.get(text.strip().lower(), text)


_SCALARS = {"int": int, "float": float, "str": str, "bool": parse_bool}


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings (the string literal after each field) of a dataclass."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def add_flags(
    parser: argparse.ArgumentParser, cls: type, prefix: str = "", skip: frozenset[str] = frozenset()
) -> None:
    """Add one optional flag per (nested) field, except the dotted names in `skip` (fields a
    config sets elsewhere, e.g. RunConfig's STAGE_ENV_FIELDS); defaults are None = 'not
    given'."""
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        if name in skip:
            continue
        sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if sub is not None and dataclasses.is_dataclass(sub):
            add_flags(parser, sub, prefix=f"{name}.", skip=skip)
            continue
        # argparse %-formats help text: a literal '%' in a docstring must be doubled
        kwargs: dict[str, Any] = {"default": None, "help": docs.get(f.name, "").replace("%", "%%")}
        kwargs["metavar"] = f.name.upper()
        kind = optional_kind(str(f.type))[0]  # an optional field's flag gives a value
        if kind in _SCALARS:
            kwargs["type"] = _SCALARS[kind]
        elif str(f.type).startswith("tuple[str"):
            kwargs["nargs"] = "*"
        elif str(f.type).startswith("tuple[float"):  # a range (LO HI) or a list of numbers
            kwargs["type"], kwargs["nargs"] = float, tuple_arity(str(f.type)) or "*"
            if kwargs["nargs"] == 2:
                kwargs["metavar"] = ("LO", "HI")
        else:
            continue
        parser.add_argument(f"--{name}", dest=f"cfg:{name}", **kwargs)


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """{'buffer.episodes': 3, ...} for the flags that were given."""
    return {
        k.removeprefix("cfg:"): (tuple(v) if isinstance(v, list) else v)
        for k, v in vars(args).items()
        if k.startswith("cfg:") and v is not None
    }


def apply(cfg: Any, changes: dict[str, Any], prefix: str = "") -> Any:
    """A copy of the frozen config with dotted-path changes applied (validated again). A
    section whose own checks do not name the flag (pia.env's EnvConfig) has its error
    prefixed with the flags given to it."""
    nested: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    for head, sub in nested.items():
        top[head] = apply(getattr(cfg, head), sub, prefix=f"{prefix}{head}.")
    try:
        return dataclasses.replace(cfg, **top)
    except ValueError as err:
        if not prefix or "--" in str(err):
            raise
        given = ", ".join(f"--{prefix}{k} {_show(v)}" for k, v in sorted(top.items()))
        raise ValueError(f"{given}: {err}") from None


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)
