"""What every agent's frozen config dataclass (pia.tdmpc2, pia.fowm, pia.iql, pia.sac) does
the same way: copies with changes, and the JSON round trip its checkpoints and goldens use."""

from __future__ import annotations

import dataclasses
from typing import Any, Self


class FrozenConfig:
    """Base of the agents' `@dataclass(frozen=True)` configs: `replace`, `to_dict`,
    `from_dict`. Subclasses validate in their own `__post_init__`, which `replace` reruns."""

    def replace(self, **changes: Any) -> Self:
        """A copy with `changes` applied (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Self:
        """Inverse of `to_dict` (JSON lists back to tuples); keys that are not fields are an
        error naming them (a schema mismatch), missing ones take the field's default."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown {cls.__name__} fields {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
