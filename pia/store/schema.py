"""The on-disk schema of a dataset: metadata, the field table, counts and the `.npy`
headers. A dataset is a directory holding `manifest.json` and one `.npy` file per field; the
manifest's counts say how many leading rows of each file are committed (reference/store.md).

Everything here is plain data and validation; `manifest.py` parses and writes the manifest,
`integrity.py` checks the field files against it, `writer.py` and `dataset.py` do the I/O.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "pia-store"
SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
LOCK = ".writer.lock"

# Fixed total length of every .npy header we write (magic + version + length + dict, padded).
# Fixed so that the writer can rewrite the shape in place when a file grows (chunked growth)
# without moving the data; 128 bytes keeps the data 64-byte aligned as NEP 1 asks.
NPY_HEADER_BYTES = 128


class DatasetError(ValueError):
    """A dataset directory, its manifest or a field file is damaged or inconsistent, or the
    store refuses an input; the message starts with the file (or argument) concerned."""


class DatasetFileMissing(DatasetError, FileNotFoundError):
    """A file the dataset needs is absent (also a FileNotFoundError)."""


def is_int(value) -> bool:
    """An integer that is not a bool (JSON `true` must not count as 1)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


@dataclass(frozen=True)
class EpisodeParam:
    """A scalar that a generator drew per episode and the policy never observed, stored in
    the optional field `episode_<name>` (<f8, one row per episode) of datasets whose
    `meta.episode_params` names it. Values must be finite and > 0."""

    unit: str
    description: str
    nominal: float
    """Value of every episode of a dataset that does not record it (older datasets, and
    data generated without the family)."""


EPISODE_PARAMS: dict[str, EpisodeParam] = {
    "grip": EpisodeParam(
        "multiplier of the surface grip of meta.surface",
        "grip scale drawn at the episode's reset (ODE grip family, buffer.ode_grip_range): "
        "the dynamics ran on surface grip x this value",
        1.0,
    ),
}
"""The per-episode parameters a dataset may record (reference/store.md, "Per-episode
parameters")."""


def check_episode_param(where: str, value: Any) -> float:
    """`value` as a float if it is a real number, finite and > 0 (a grip scale or another
    physical multiplier), else DatasetError naming `where`."""
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )
    if not ok or not (math.isfinite(value) and value > 0.0):
        raise DatasetError(f"{where}: {value!r} must be a finite number > 0")
    return float(value)


@dataclass(frozen=True)
class DatasetMeta:
    """What a dataset holds and how it was made; stored in the manifest, checked on append and
    on merge (samplers refuse datasets whose layout or action semantics differ)."""

    obs_layout: str
    """Name of the observation layout, e.g. "acgym-125-v1" (pia.env.observation.LAYOUT_NAME)."""
    obs_dim: int
    """Channels per observation (125 for acgym-125-v1)."""
    act_dim: int
    """Channels per action (3: steering, throttle, brake for acgym-delta-v1)."""
    action_semantics: str
    """Name of the action convention, e.g. "acgym-delta-v1"; actions of different semantics
    must never be mixed in one batch."""
    track_id: str
    """Track the episodes were driven on (paper code or track name, e.g. "SIL")."""
    source_id: str
    """Data source: "ode", "ode_simplified", "target", ... (the task one-hot of Sec. 3.4)."""
    surface: str = "optimal"
    """Surface condition (pia.params.SURFACE_GRIP key)."""
    dynamics: str = ""
    """Dynamics model name (pia.dynamics.registry) that generated the data."""
    dynamics_digest: str = ""
    """Dynamics.params_digest() of that model: detects data made with other parameters."""
    policy: str = ""
    """Generating policy, e.g. "sac", "reference-driver", "tdmpc2-finetune"."""
    seed: int = 0
    """Seed of the generating run."""
    code_version: str = ""
    """pia.__version__ of the writer; filled in by DatasetWriter when empty."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form JSON-serialisable provenance (config, host, notes)."""
    episode_params: tuple[str, ...] = ()
    """Names of EPISODE_PARAMS recorded per episode (field `episode_<name>` each), e.g.
    ("grip",) for the ODE grip family; () for datasets that record none, and then absent
    from the manifest, so that datasets written before it read (and fingerprint) as they
    were."""

    def __post_init__(self) -> None:
        for name in ("obs_layout", "action_semantics", "track_id", "source_id"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"DatasetMeta.{name} must be a non-empty string, got {value!r}")
        for name in ("surface", "dynamics", "dynamics_digest", "policy", "code_version"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(
                    f"DatasetMeta.{name} must be a string, got {getattr(self, name)!r}"
                )
        for name in ("obs_dim", "act_dim"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise ValueError(f"DatasetMeta.{name} must be a positive int, got {value!r}")
            object.__setattr__(self, name, int(value))
        if not is_int(self.seed):
            raise ValueError(f"DatasetMeta.seed must be an int, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        if not isinstance(self.extra, dict):
            raise ValueError(f"DatasetMeta.extra must be a dict, got {self.extra!r}")
        try:
            text = json.dumps(self.extra, allow_nan=False)
        except (TypeError, ValueError) as err:
            raise ValueError(f"DatasetMeta.extra must be JSON-serialisable: {err}") from None
        # As it will read back from the manifest (tuples become lists, keys strings), so that
        # a writer's meta compares equal to the stored one.
        object.__setattr__(self, "extra", json.loads(text))
        names = self.episode_params
        if not isinstance(names, tuple | list) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"DatasetMeta.episode_params must be a list of names, got {names!r}")
        unknown = sorted(set(names) - set(EPISODE_PARAMS))
        if unknown or len(set(names)) != len(names):
            raise ValueError(
                f"DatasetMeta.episode_params {list(names)}: each of {sorted(EPISODE_PARAMS)} "
                f"at most once (unknown: {unknown})"
            )
        object.__setattr__(self, "episode_params", tuple(names))

    def to_json(self) -> dict[str, Any]:
        blob = dataclasses.asdict(self)
        if self.episode_params:
            blob["episode_params"] = list(self.episode_params)
        else:  # absent, as in every manifest written before per-episode parameters existed
            del blob["episode_params"]
        return blob

    @classmethod
    def from_json(cls, blob: dict[str, Any]) -> DatasetMeta:
        if not isinstance(blob, dict):
            raise ValueError(f"manifest meta must be a JSON object, got {blob!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(blob) - names)
        if unknown:
            raise ValueError(f"manifest meta has unknown fields {unknown}")
        missing = sorted(
            n
            for n in (
                "obs_layout",
                "obs_dim",
                "act_dim",
                "action_semantics",
                "track_id",
                "source_id",
            )
            if n not in blob
        )
        if missing:
            raise ValueError(f"manifest meta lacks fields {missing}")
        return cls(**blob)


def first_meta_difference(a: DatasetMeta, b: DatasetMeta, names=None) -> str | None:
    """Name of the first field (in `names`, default all) where `a` and `b` differ, else None."""
    names = names or [f.name for f in dataclasses.fields(DatasetMeta)]
    for name in names:
        if getattr(a, name) != getattr(b, name):
            return name
    return None


# Fields that must agree for two datasets to be sampled into one batch.
MERGE_FIELDS = ("obs_layout", "action_semantics", "obs_dim", "act_dim")


def check_mergeable(metas: list[DatasetMeta], labels: list[str]) -> None:
    """Raise ValueError naming the field (and datasets) where `metas` cannot be mixed."""
    for meta, label in zip(metas[1:], labels[1:], strict=True):
        name = first_meta_difference(metas[0], meta, MERGE_FIELDS)
        if name is not None:
            raise ValueError(
                f"cannot merge datasets: {name} differs ({labels[0]}: "
                f"{getattr(metas[0], name)!r}, {label}: {getattr(meta, name)!r})"
            )


@dataclass(frozen=True)
class FieldSpec:
    """One `.npy` file of a dataset: which axis its rows run along, dtype, per-row shape, unit."""

    name: str
    """Field name; the file is `<name>.npy`."""
    axis: str
    """Row axis: "obs" (one row per observation, T+1 per episode), "transition" (T per
    episode) or "episode" (one row per episode)."""
    dtype: str
    """NumPy dtype string, little-endian (e.g. "<f4")."""
    row_shape: tuple[int, ...]
    """Shape of one row."""
    unit: str
    """Physical unit or meaning of the values."""
    description: str

    @property
    def file(self) -> str:
        return f"{self.name}.npy"

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "row_shape": list(self.row_shape), "file": self.file}


def field_table(meta: DatasetMeta) -> tuple[FieldSpec, ...]:
    """The fields of a dataset with this metadata (reference/store.md, "Files")."""
    return (
        FieldSpec(
            "obs",
            "obs",
            "<f4",
            (meta.obs_dim,),
            f"layout {meta.obs_layout}",
            "observations o_0..o_T of each episode, final one included; next_obs of "
            "transition t is row t+1 of the same episode",
        ),
        FieldSpec(
            "action",
            "transition",
            "<f4",
            (meta.act_dim,),
            f"semantics {meta.action_semantics}",
            "action a_t taken in o_t",
        ),
        FieldSpec(
            "reward",
            "transition",
            "<f4",
            (),
            "reward units of the env",
            "reward r_t received for (o_t, a_t)",
        ),
        FieldSpec(
            "episode_obs_start",
            "episode",
            "<i8",
            (),
            "row index into obs",
            "first obs row of the episode (= trans_start + episode index)",
        ),
        FieldSpec(
            "episode_trans_start",
            "episode",
            "<i8",
            (),
            "row index into action/reward",
            "first transition row of the episode",
        ),
        FieldSpec(
            "episode_length",
            "episode",
            "<i8",
            (),
            "transitions",
            "number of transitions T >= 1 (the episode has T+1 observations)",
        ),
        FieldSpec(
            "episode_terminated",
            "episode",
            "|b1",
            (),
            "bool",
            "episode ended in a terminal state (no bootstrap after its last transition)",
        ),
        FieldSpec(
            "episode_truncated",
            "episode",
            "|b1",
            (),
            "bool",
            "episode was cut off (time limit); the last transition bootstraps",
        ),
        FieldSpec(
            "episode_return",
            "episode",
            "<f8",
            (),
            "reward units of the env",
            "undiscounted sum of the episode's rewards (float64)",
        ),
        *(
            FieldSpec(f"episode_{name}", "episode", "<f8", (), p.unit, p.description)
            for name, p in ((n, EPISODE_PARAMS[n]) for n in meta.episode_params)
        ),
    )


@dataclass(frozen=True)
class Counts:
    """Committed rows: readers use exactly these leading rows of each file."""

    episodes: int
    transitions: int

    @property
    def observations(self) -> int:
        return self.transitions + self.episodes

    def rows(self, axis: str) -> int:
        return {"obs": self.observations, "transition": self.transitions, "episode": self.episodes}[
            axis
        ]


def row_bytes(spec: FieldSpec) -> int:
    return np.dtype(spec.dtype).itemsize * math.prod(spec.row_shape)


def read_manifest(path: Path) -> tuple[DatasetMeta, Counts, int]:
    """(meta, counts, commit) of `path/manifest.json` (pia.store.manifest does the work)."""
    from pia.store.manifest import read_manifest_full

    m = read_manifest_full(path)
    return m.meta, m.counts, m.commit


def write_manifest(path: Path, meta: DatasetMeta, counts: Counts, commit: int, **kw) -> None:
    """pia.store.manifest.write_manifest, kept here for callers of the schema module."""
    from pia.store.manifest import write_manifest as write

    write(path, meta, counts, commit, **kw)


def npy_header(dtype: str, shape: tuple[int, ...]) -> bytes:
    """A version-1.0 .npy header of exactly NPY_HEADER_BYTES bytes (C order)."""
    text = f"{{'descr': {dtype!r}, 'fortran_order': False, 'shape': {tuple(shape)!r}, }}"
    room = NPY_HEADER_BYTES - 10 - 1  # magic(6) + version(2) + length(2); trailing newline
    if len(text) > room:
        raise ValueError(f"npy header for shape {shape} exceeds {NPY_HEADER_BYTES} bytes")
    body = text.ljust(room).encode("latin1") + b"\n"
    return b"\x93NUMPY\x01\x00" + (len(body)).to_bytes(2, "little") + body


def read_npy_header(file: Path) -> tuple[np.dtype, tuple[int, ...], int]:
    """(dtype, shape, data offset) of a .npy file; DatasetError if it is not a plain C-order
    array file or cannot be read."""
    try:
        f = open(file, "rb")
    except OSError as err:
        raise DatasetError(f"{file}: cannot read ({err.strerror or err})") from None
    with f:
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            else:
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
        except Exception as err:  # numpy's parser raises ValueError, SyntaxError, TokenError...
            raise DatasetError(f"{file}: not a valid .npy file ({err!r:.200})") from None
        offset = f.tell()
    if fortran or dtype.hasobject:
        raise DatasetError(f"{file}: fortran-order or object arrays are not allowed")
    return dtype, shape, offset
