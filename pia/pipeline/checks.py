"""Validation of the frozen config dataclasses, driven by field metadata.

Each field states its rule where it is defined, `episodes: int = param(4, lo=1)`, and
`validate(obj, section)` checks every field against its annotation (int, float, str, bool,
tuple[str, ...], tuple[float, ...] or a fixed tuple[float, float]; `int | None` and
`float | None` accept None, "not given") and its rule when the object is built. A bad
value raises ValueError naming the flag and the value given (`--buffer.episodes -5: must
be an integer >= 1`), so a command stops before any work and before its run directory
records the config. A new field only needs its `param(...)`: tests check that every field
of every section has a rule.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

RULE = "pia.rule"
"""Key of the field metadata holding its `Rule`."""


@dataclass(frozen=True)
class Rule:
    """What a field accepts besides its annotated type."""

    lo: float | None = None
    """Lower bound (inclusive unless `lo_open`)."""
    hi: float | None = None
    """Upper bound (inclusive unless `hi_open`)."""
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | Callable[[], Iterable[str]] | None = None
    """Allowed values (of each item, for tuples); a callable is resolved when checking, so
    that vocabularies owned by other modules (surfaces, dynamics) are imported lazily."""
    nonempty: bool = False
    """Strings (and each item of a tuple) must not be empty."""
    unique: bool = False
    """Tuples must not repeat an item."""

    def interval(self) -> str:
        lo, hi = _fmt(self.lo), _fmt(self.hi)
        if self.lo is not None and self.hi is not None:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"in {left}{lo}, {hi}{right}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {lo}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {hi}"
        return ""

    def allowed(self) -> tuple[str, ...] | None:
        if self.choices is None:
            return None
        return tuple(self.choices() if callable(self.choices) else self.choices)


def _fmt(bound: float | None) -> str:
    if bound is None:
        return ""
    return f"{bound:_}" if isinstance(bound, int) else f"{bound:g}"


def param(default: Any, **rule: Any) -> Any:
    """A dataclass field with default `default` and the `Rule(**rule)` that validates it."""
    return dataclasses.field(default=default, metadata={RULE: Rule(**rule)})


def flag(section: str, name: str) -> str:
    """The command-line flag of a field: `--section.name`, or `--name` at the top level."""
    return f"--{section}.{name}" if section else f"--{name}"


def _in_range(value: float, r: Rule) -> bool:
    if r.lo is not None and (value <= r.lo if r.lo_open else value < r.lo):
        return False
    return not (r.hi is not None and (value >= r.hi if r.hi_open else value > r.hi))


def _check_scalar(where: str, kind: str, value: Any, r: Rule) -> None:
    if kind in ("int", "float"):
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if kind == "int" and not is_int:
            raise ValueError(f"{where} {value!r}: must be an integer")
        if kind == "float" and not (is_int or isinstance(value, float)):
            raise ValueError(f"{where} {value!r}: must be a number")
        if not math.isfinite(value) or not _in_range(value, r):
            noun = "an integer" if kind == "int" else "a finite number"
            raise ValueError(f"{where} {value!r}: must be {noun} {r.interval()}".rstrip())
        return
    if not isinstance(value, str):
        raise ValueError(f"{where} {value!r}: must be a string")
    if r.nonempty and not value:
        raise ValueError(f"{where} is empty: give a value")
    allowed = r.allowed()
    if allowed is not None and value not in allowed:
        raise ValueError(f"{where} {value!r}: choose one of {list(allowed)}")


def tuple_arity(kind: str) -> int | None:
    """Items of a fixed-length tuple annotation ('tuple[float, float]' -> 2); None for a
    variable one ('tuple[float, ...]')."""
    items = [t.strip() for t in kind.removeprefix("tuple[").removesuffix("]").split(",")]
    return None if "..." in items else len(items)


def _check_floats(where: str, kind: str, value: Any, r: Rule) -> None:
    arity = tuple_arity(kind)
    if not isinstance(value, tuple) or (arity is not None and len(value) != arity):
        raise ValueError(f"{where} {value!r}: must be {arity or 'a list of'} numbers")
    for item in value:
        _check_scalar(f"{where} entry", "float", item, r)


def optional_kind(kind: str) -> tuple[str, bool]:
    """('int', True) for 'int | None', (kind, False) for any other annotation."""
    base = kind.removesuffix(" | None")
    return base, base != kind


def validate(obj: Any, section: str) -> None:
    """Check every field of the dataclass instance `obj` (flags `--section.field`)."""
    for f in dataclasses.fields(obj):
        value, where = getattr(obj, f.name), flag(section, f.name)
        rule = f.metadata.get(RULE)
        if rule is None:
            factory = f.default_factory
            if dataclasses.is_dataclass(factory) and isinstance(factory, type):
                if not isinstance(value, factory):
                    raise ValueError(f"{where}: expected a {factory.__name__}, got {value!r}")
                continue
            raise TypeError(f"{type(obj).__name__}.{f.name} has no validation rule (use param)")
        kind = f.type.__name__ if isinstance(f.type, type) else str(f.type)
        kind, optional = optional_kind(kind)
        if optional and value is None:
            continue  # 'not given': the field's docstring says what stands in (a preset's)
        if kind.startswith("tuple[str"):
            if not isinstance(value, tuple):
                raise ValueError(f"{where} {value!r}: must be a list of strings")
            for item in value:
                _check_scalar(f"{where} entry", "str", item, rule)
            if rule.unique and len(set(value)) != len(value):
                repeated = sorted({v for v in value if value.count(v) > 1})
                raise ValueError(f"{where} repeats {repeated}: list each once")
        elif kind.startswith("tuple[float"):
            _check_floats(where, kind, value, rule)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"{where} {value!r}: must be true or false")
        elif kind in ("int", "float", "str"):
            _check_scalar(where, kind, value, rule)
        else:
            raise TypeError(f"{type(obj).__name__}.{f.name}: no validation for type {kind}")
