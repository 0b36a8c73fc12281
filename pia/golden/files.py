"""Golden files on disk: one sidecar schema for every set, the writer and loader, the regen
that never changes a committed array silently, and the check of a foreign implementation.

A golden file is a pair golden/<path>.npz (arrays, read with allow_pickle=False) and
golden/<path>.json (the sidecar). Every sidecar has the fields of `SIDECAR_FIELDS`, in that
order; `validate` checks one against its arrays. A generator (pia.golden.<set>.build)
returns `GoldenFile`s; `regen` compares each with the committed file before writing:

- arrays identical (dtype, shape, values, NaN where NaN) and the same sidecar apart from
  provenance: nothing is written;
- arrays identical, sidecar changed (schema, description, tolerances): the sidecar is
  rewritten, the .npz kept byte for byte;
- an array changed: reported (per array, with the file's tolerances) and refused, unless
  `accept_changes` (`--accept-changes`: a deliberate act; the commit says why).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from pia.golden.compare import DEFAULT, check_tolerance, compare, identical

ROOT = Path(__file__).resolve().parents[2]
GOLDEN_DIR = ROOT / "golden"
SCHEMA = "pia-golden-1"

SIDECAR_FIELDS: dict[str, str] = {
    "schema": f"always {SCHEMA!r}",
    "set": "the golden set: a folder of golden/ and a module pia.golden.<set>",
    "file": "the .npz this sidecar describes, relative to golden/",
    "description": "what the file holds and how it was made",
    "generator": "the module whose build() wrote it",
    "regen": "the command that regenerates it",
    "git_commit": "HEAD of the checkout that wrote it",
    "created": "when it was written, UTC, ISO 8601",
    "versions": "python, numpy, jax, optax and pia versions and the CPU of the writer",
    "arrays": "name -> shape, dtype and, where known, unit, axes (one name per axis) and "
    "labels (axis name -> the names of its entries)",
    "inputs": "the arrays a port feeds to its implementation; the others are outputs",
    "tolerances": "entry -> atol, rtol, unit, reason [, last_axis, period] "
    "(pia.golden.compare); an entry per output, or '*' for all arrays",
    "case": "set-specific: scenario, seeds, configuration, digests, golden files used",
}
"""The one sidecar schema: field -> meaning."""

PROVENANCE = ("git_commit", "created", "versions")
"""Sidecar fields that say who wrote the file, not what it holds (ignored by regen's
'changed?' test)."""


@dataclass(frozen=True)
class GoldenFile:
    """What a generator produces for one golden file (written by `write`)."""

    path: str
    """Relative to golden/, without suffix: 'ode/ode/slalom'."""
    description: str
    """What the file holds (the sidecar's description)."""
    arrays: dict[str, np.ndarray]
    """Every array of the .npz, inputs and outputs."""
    inputs: tuple[str, ...]
    """The arrays a port feeds to its implementation."""
    tolerances: dict[str, dict]
    """Tolerance entries (pia.golden.compare) of the compared arrays."""
    case: dict
    """Set-specific details (JSON-serialisable)."""
    array_info: dict[str, dict] = field(default_factory=dict)
    """Per array, optional: unit, axes, labels."""
    compressed: bool = True
    """np.savez_compressed (else np.savez)."""


def sidecar(gf: GoldenFile, set_name: str) -> dict:
    """The sidecar of `gf` in the schema of `SIDECAR_FIELDS` (provenance filled in now)."""
    from pia.checkpoint import git_commit, versions

    arrays = {
        k: {
            "shape": list(np.shape(v)),
            "dtype": str(np.asarray(v).dtype),
            **gf.array_info.get(k, {}),
        }
        for k, v in gf.arrays.items()
    }
    meta = {
        "schema": SCHEMA,
        "set": set_name,
        "file": f"{gf.path}.npz",
        "description": gf.description,
        "generator": f"pia.golden.{set_name}",
        "regen": f"python cli.py golden {set_name} --regen",
        "git_commit": git_commit(ROOT),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "versions": versions(),
        "arrays": arrays,
        "inputs": list(gf.inputs),
        "tolerances": gf.tolerances,
        "case": gf.case,
    }
    return json.loads(json.dumps(meta, allow_nan=False))  # JSON types, as read back


def validate(meta: dict, arrays: dict[str, np.ndarray] | None = None) -> None:
    """ValueError naming the file and the problem unless `meta` follows the schema (and
    describes `arrays`, if given: same names, shapes and dtypes)."""
    where = meta.get("file", "sidecar")
    missing = [k for k in SIDECAR_FIELDS if k not in meta]
    extra = [k for k in meta if k not in SIDECAR_FIELDS]
    if missing or extra:
        raise ValueError(f"{where}: sidecar lacks {missing}, has unknown fields {extra}")
    if meta["schema"] != SCHEMA:
        raise ValueError(f"{where}: schema {meta['schema']!r}, expected {SCHEMA!r}")
    names = set(meta["arrays"])
    if not set(meta["inputs"]) <= names:
        raise ValueError(f"{where}: inputs {sorted(set(meta['inputs']) - names)} not in arrays")
    for key, entry in meta["tolerances"].items():
        check_tolerance(entry, key)
        if key != DEFAULT and key.split(":", 1)[0] not in names:
            raise ValueError(f"{where}: tolerance {key!r} names no array")
    compared = {k.split(":", 1)[0] for k in meta["tolerances"]}
    uncovered = names - set(meta["inputs"]) - compared
    if uncovered and DEFAULT not in meta["tolerances"]:
        raise ValueError(f"{where}: outputs {sorted(uncovered)} have no tolerance")
    if arrays is not None:
        stored = {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in arrays.items()}
        described = {k: {f: v[f] for f in ("shape", "dtype")} for k, v in meta["arrays"].items()}
        if stored != described:
            diff = sorted(k for k in stored.keys() | described.keys()
                          if stored.get(k) != described.get(k))  # fmt: skip
            raise ValueError(f"{where}: arrays {diff} differ from the sidecar's description")


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of an .npz (allow_pickle=False)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def load(path: str | Path, golden_dir: Path = GOLDEN_DIR) -> tuple[dict, dict[str, np.ndarray]]:
    """(sidecar, arrays) of a golden file: 'ode/ode/slalom' (relative to golden_dir) or a
    path to its .npz or .json."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = golden_dir / p
    p = p.with_suffix("")
    meta = json.loads(p.with_suffix(".json").read_text())
    return meta, read_arrays(p.with_suffix(".npz"))


def compare_file(meta: dict, stored: dict, actual: dict) -> str | None:
    """`compare` of `actual` with a golden file's arrays under its sidecar's tolerances,
    labelled golden/<file>, with the sidecar's axis names and labels."""
    return compare(stored, actual, meta["tolerances"], f"golden/{meta['file']}", meta["arrays"])


def _atomic(path: Path, write: Callable) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; golden files are for everyone
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def dumps(obj, indent: int = 0) -> str:
    """JSON with one key per line and every list of plain values on one line (shapes,
    labels, channel indices stay readable)."""
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(obj, dict) and obj:
        items = [f"{inner}{json.dumps(k)}: {dumps(v, indent + 2)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(obj, list) and any(isinstance(v, dict | list) for v in obj):
        items = [f"{inner}{dumps(v, indent + 2)}" for v in obj]
        return "[\n" + ",\n".join(items) + f"\n{pad}]"
    return json.dumps(obj, allow_nan=False)


def write_sidecar(path: Path, meta: dict) -> None:
    blob = (dumps(meta) + "\n").encode()
    _atomic(path.with_suffix(".json"), lambda f: f.write(blob))


def write(gf: GoldenFile, set_name: str, golden_dir: Path = GOLDEN_DIR, arrays: bool = True):
    """Write golden/<gf.path>.npz (unless `arrays` is False: only the sidecar) and .json."""
    path = golden_dir / gf.path
    meta = sidecar(gf, set_name)
    validate(meta, {k: np.asarray(v) for k, v in gf.arrays.items()})
    if arrays:
        save = np.savez_compressed if gf.compressed else np.savez
        _atomic(path.with_suffix(".npz"), lambda f: save(f, **gf.arrays))
    write_sidecar(path, meta)


def _body(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k not in PROVENANCE}


def changed_arrays(old: dict[str, np.ndarray], new: dict[str, np.ndarray]) -> list[str]:
    """Names of the arrays that are not `identical` (added and removed ones included)."""
    names = sorted(old.keys() | new.keys())
    return [k for k in names if k not in old or k not in new or not identical(old[k], new[k])]


def regen_file(
    gf: GoldenFile,
    set_name: str,
    golden_dir: Path = GOLDEN_DIR,
    accept_changes: bool = False,
    dry_run: bool = False,
    keep_arrays: bool = False,
) -> tuple[str, str]:
    """Regenerate one file (see the module docstring): (status, detail) with status
    'unchanged', 'sidecar' (only the sidecar differs), 'new', 'changed' (written, with
    accept_changes) or 'refused' (arrays differ; nothing written).

    keep_arrays: where the arrays differ but every one is within the generator's (new)
    tolerances, write only the sidecar and keep the committed arrays and their provenance
    (status 'sidecar'): how a tolerance or description changes on a machine whose floats
    differ from the writer's in the last bits (another CPU); beyond tolerance, or with an
    array added or removed (the committed file would not hold what the sidecar lists), it
    refuses."""
    path = golden_dir / gf.path
    new = {k: np.asarray(v) for k, v in gf.arrays.items()}
    if not path.with_suffix(".npz").exists():
        if not dry_run:
            write(gf, set_name, golden_dir)
        return "new", f"{len(new)} arrays"
    old_meta, old = load(path)
    changed = changed_arrays(old, new)
    if changed:
        report = compare(old, new, gf.tolerances, f"golden/{gf.path}.npz", None) or ""
        detail = f"arrays not identical: {changed}; against the file's tolerances: " + (
            report.replace("\n", "\n    ") if report else "all within tolerance"
        )
        if keep_arrays and not report and set(old) == set(new):  # an added array needs a write
            kept = {**sidecar(gf, set_name), "arrays": old_meta["arrays"]}
            kept.update({k: old_meta[k] for k in PROVENANCE})
            if _body(kept) == _body(old_meta):
                return "unchanged", f"arrays {changed} differ here within tolerance; kept"
            if not dry_run:
                write_sidecar(path, kept)
            return "sidecar", (f"arrays within the new tolerances ({changed} differ in the "
                               "last bits here); committed arrays and provenance kept")  # fmt: skip
        if not accept_changes:
            return "refused", detail
        if not dry_run:
            write(gf, set_name, golden_dir)
        return "changed", detail
    if _body(sidecar(gf, set_name)) == _body(old_meta):
        return "unchanged", ""
    if not dry_run:
        write(gf, set_name, golden_dir, arrays=False)
    return "sidecar", "arrays identical; only the sidecar differs"


def committed(set_name: str, golden_dir: Path = GOLDEN_DIR) -> list[str]:
    """Paths (relative to golden_dir, no suffix) of the committed files of a set."""
    folder = golden_dir / set_name
    return sorted(str(p.relative_to(golden_dir).with_suffix("")) for p in folder.rglob("*.json"))


def check_actual(
    set_name: str, actual_dir: Path, golden_dir: Path = GOLDEN_DIR, out: Callable = print
) -> int:
    """Compare a foreign implementation's outputs with a golden set: for every golden file
    golden/<path>.npz whose twin actual_dir/<path>.npz exists, each output array the twin
    holds is compared within the sidecar's tolerances (outputs it lacks are listed, not
    failed: a port checks layer by layer). Returns the number of failing files; no twin at
    all counts as one failure."""
    failures, found = 0, 0
    for rel in committed(set_name, golden_dir):
        twin = Path(actual_dir) / f"{rel}.npz"
        if not twin.exists():
            continue
        found += 1
        meta, golden = load(rel, golden_dir)
        actual = read_arrays(twin)
        # only what the twin provides: its arrays' entries, and '*' over its arrays
        given = {k: v for k, v in meta["tolerances"].items()
                 if k == DEFAULT or k.split(":", 1)[0] in actual}  # fmt: skip
        provided = {k: v for k, v in golden.items() if k in actual}
        report = compare(provided, actual, given, f"golden/{rel}.npz", meta["arrays"])
        named = {k.split(":", 1)[0] for k in meta["tolerances"] if k != DEFAULT}
        lacking = sorted(named - set(actual))
        outputs = given
        out(report or f"ok golden/{rel}.npz ({len(outputs)} entries)")
        if lacking:
            out(f"   not provided: {', '.join(lacking)}")
        failures += report is not None
    if not found:
        out(f"no file of golden/{set_name}/ has a twin under {actual_dir}")
        return 1
    return failures


def regen(
    sets: Iterable[tuple[str, Callable[[], list[GoldenFile]]]],
    golden_dir: Path = GOLDEN_DIR,
    accept_changes: bool = False,
    dry_run: bool = False,
    out: Callable = print,
    keep_arrays: bool = False,
) -> int:
    """Regenerate the given (set name, build) pairs; 1 if a file was refused, else 0.
    Files of a set that its generator no longer produces are listed, never deleted."""
    refused = 0
    for name, build in sets:
        out(f"== golden/{name}/")
        files = build()
        for gf in files:
            status, detail = regen_file(gf, name, golden_dir, accept_changes, dry_run, keep_arrays)
            out(f"{status:9s} golden/{gf.path}.npz" + (f": {detail}" if detail else ""))
            refused += status == "refused"
        stale = sorted(set(committed(name, golden_dir)) - {gf.path for gf in files})
        for rel in stale:
            out(f"stale     golden/{rel}.npz: no longer generated (delete it by hand)")
    if refused:
        out(f"{refused} file(s) refused: pass --accept-changes to overwrite (and say why)")
    if dry_run:
        out("(dry run: nothing written)")
    return 1 if refused else 0
