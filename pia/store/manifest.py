"""The manifest: `manifest.json` of a dataset, its strict parser and its atomic writer.

The manifest says which leading rows of each field file are committed, and (since checksums
were added) the crc32 of every block of those rows' bytes and of its own content. Any damage
or wrong type raises DatasetError naming the file and what is wrong (reference/store.md).
"""

from __future__ import annotations

import json
import os
import tempfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pia.store.schema import (
    FORMAT,
    MANIFEST,
    SCHEMA_VERSION,
    Counts,
    DatasetError,
    DatasetFileMissing,
    DatasetMeta,
    field_table,
    is_int,
    row_bytes,
)

# Data bytes of a field covered by one crc32 (reference/store.md, Integrity): 4 MiB keeps the
# manifest of a 50M-transition store near 100 kB while one block is verified in ~1 ms.
CHECKSUM_BLOCK_BYTES = 4 << 20


@dataclass(frozen=True)
class Checksums:
    """crc32 of every `block_bytes` block of each field's committed data bytes (the bytes
    after the `.npy` header, up to the committed rows); the last block of a field may be
    partial. Detects bit flips that the structural checks cannot see."""

    block_bytes: int
    blocks: dict[str, tuple[int, ...]]
    """Field name -> crc32 of blocks 0, 1, ..., ceil(committed bytes / block_bytes) - 1."""

    def to_json(self) -> dict[str, Any]:
        return {
            "algorithm": "crc32",
            "block_bytes": self.block_bytes,
            "blocks": {k: list(v) for k, v in self.blocks.items()},
        }


@dataclass(frozen=True)
class Manifest:
    """The parsed `manifest.json`. `checksums` is None for a dataset written before
    checksums existed (readable; a writer adds them on resume, reference/store.md)."""

    meta: DatasetMeta
    counts: Counts
    commit: int
    checksums: Checksums | None


def _content_crc(blob: dict[str, Any]) -> int:
    """crc32 of the manifest's content (all keys but `manifest_crc32`, canonical JSON), so
    that whitespace does not matter and any change of a value does."""
    body = {k: v for k, v in blob.items() if k != "manifest_crc32"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return zlib.crc32(text.encode())


def manifest_blob(
    meta: DatasetMeta, counts: Counts, commit: int, checksums: Checksums | None = None
) -> dict[str, Any]:
    blob: dict[str, Any] = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "meta": meta.to_json(),
        "counts": {
            "episodes": counts.episodes,
            "transitions": counts.transitions,
            "observations": counts.observations,
        },
        "commit": commit,
        "fields": [f.to_json() for f in field_table(meta)],
    }
    if checksums is not None:
        blob["checksums"] = checksums.to_json()
        blob["manifest_crc32"] = _content_crc(blob)
    return blob


_KEYS = {"format", "schema_version", "meta", "counts", "commit", "fields"}
_OPTIONAL_KEYS = {"checksums", "manifest_crc32"}  # both or neither (older datasets: neither)


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [k for k, _ in pairs]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ValueError(f"duplicate keys {dup}")
    return dict(pairs)


def _no_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def read_manifest(path: Path) -> tuple[DatasetMeta, Counts, int]:
    """(meta, counts, commit) of `path/manifest.json`; DatasetError naming what is wrong."""
    m = read_manifest_full(path)
    return m.meta, m.counts, m.commit


def read_manifest_full(path: Path) -> Manifest:
    """Parse and check `path/manifest.json` completely (types, counts, field table,
    checksums); DatasetError naming the file and what is wrong, never a bare traceback."""
    file = Path(path) / MANIFEST
    if not file.is_file():
        raise DatasetFileMissing(f"{path}: not a pia dataset (no {MANIFEST})")
    try:
        blob = json.loads(
            file.read_bytes(), object_pairs_hook=_no_duplicate_keys, parse_constant=_no_constant
        )
    except OSError as err:
        raise DatasetError(f"{file}: cannot read ({err.strerror or err})") from None
    except ValueError as err:  # JSONDecodeError, UnicodeDecodeError, the hooks above
        raise DatasetError(f"{file}: malformed JSON ({err})") from None
    if not isinstance(blob, dict):
        raise DatasetError(f"{file}: must hold a JSON object, holds a {type(blob).__name__}")
    if blob.get("format") != FORMAT:
        raise DatasetError(f"{file}: format is {blob.get('format')!r}, expected {FORMAT!r}")
    version = blob.get("schema_version")
    if not is_int(version) or version != SCHEMA_VERSION:
        raise DatasetError(f"{file}: schema_version {version!r}, this code reads {SCHEMA_VERSION}")
    missing = sorted(_KEYS - set(blob))
    unknown = sorted(set(blob) - _KEYS - _OPTIONAL_KEYS)
    if missing or unknown:
        raise DatasetError(f"{file}: missing keys {missing}, unknown keys {unknown}")
    if len(_OPTIONAL_KEYS & set(blob)) == 1:
        raise DatasetError(f"{file}: has one of {sorted(_OPTIONAL_KEYS)} without the other")
    try:
        meta = DatasetMeta.from_json(blob["meta"])
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{file}: bad meta: {err}") from None
    counts = _parse_counts(file, blob["counts"])
    commit = blob["commit"]
    if not is_int(commit) or commit < 0:
        raise DatasetError(f"{file}: commit must be an int >= 0, got {commit!r}")
    _check_fields(file, blob["fields"], meta)
    checksums = None
    if "checksums" in blob:
        checksums = _parse_checksums(file, blob["checksums"], meta, counts)
    # Last: the checks above name what is wrong more precisely than a checksum can.
    if "manifest_crc32" in blob and blob["manifest_crc32"] != _content_crc(blob):
        raise DatasetError(
            f"{file}: content does not match its manifest_crc32 {blob['manifest_crc32']!r}: "
            f"the manifest was changed or damaged after the writer wrote it"
        )
    return Manifest(meta, counts, int(commit), checksums)


def _parse_counts(file: Path, c: Any) -> Counts:
    names = ("episodes", "transitions", "observations")
    if not isinstance(c, dict) or set(c) != set(names) or not all(is_int(c[n]) for n in names):
        raise DatasetError(f"{file}: counts must be {{{', '.join(names)}: int}}, got {c!r}")
    counts = Counts(int(c["episodes"]), int(c["transitions"]))
    if counts.episodes < 0 or counts.transitions < counts.episodes:
        raise DatasetError(f"{file}: impossible counts {c!r} (each episode has >= 1 transition)")
    if counts.episodes == 0 and counts.transitions > 0:
        raise DatasetError(f"{file}: impossible counts {c!r} (transitions without episodes)")
    if c["observations"] != counts.observations:
        raise DatasetError(
            f"{file}: counts.observations {c['observations']!r} != "
            f"transitions + episodes = {counts.observations}"
        )
    return counts


def _check_fields(file: Path, fields: Any, meta: DatasetMeta) -> None:
    expected = [f.to_json() for f in field_table(meta)]
    if fields == expected:
        return
    if not isinstance(fields, list):
        raise DatasetError(f"{file}: fields must be a list, got {type(fields).__name__}")
    got = {f.get("name"): f for f in fields if isinstance(f, dict)}
    for spec in expected:
        if got.get(spec["name"]) != spec:
            raise DatasetError(
                f"{file}: field {spec['name']!r} is {got.get(spec['name'])}, "
                f"schema {SCHEMA_VERSION} says {spec}"
            )
    extra = sorted(map(str, set(got) - {e["name"] for e in expected}))
    raise DatasetError(f"{file}: unexpected fields {extra} (or duplicated / non-object entries)")


def _parse_checksums(file: Path, c: Any, meta: DatasetMeta, counts: Counts) -> Checksums:
    if not isinstance(c, dict) or set(c) != {"algorithm", "block_bytes", "blocks"}:
        raise DatasetError(
            f"{file}: checksums must be {{algorithm, block_bytes, blocks}}, got {c!r:.200}"
        )
    if c["algorithm"] != "crc32":
        raise DatasetError(f"{file}: checksum algorithm {c['algorithm']!r}, expected 'crc32'")
    block = c["block_bytes"]
    if not is_int(block) or block < 1:
        raise DatasetError(f"{file}: checksums.block_bytes must be an int >= 1, got {block!r}")
    specs = field_table(meta)
    blocks = c["blocks"]
    if not isinstance(blocks, dict) or set(blocks) != {s.name for s in specs}:
        raise DatasetError(f"{file}: checksums.blocks must have one list per field")
    out = {}
    for spec in specs:
        crcs = blocks[spec.name]
        want = -(-counts.rows(spec.axis) * row_bytes(spec) // block)
        ok = isinstance(crcs, list) and all(is_int(x) and 0 <= x < 2**32 for x in crcs)
        if not ok or len(crcs) != want:
            raise DatasetError(
                f"{file}: checksums.blocks[{spec.name!r}] must be {want} crc32 values "
                f"(committed rows / block), got {crcs!r:.100}"
            )
        out[spec.name] = tuple(int(x) for x in crcs)
    return Checksums(int(block), out)


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_manifest(
    path: Path,
    meta: DatasetMeta,
    counts: Counts,
    commit: int,
    durable: bool = True,
    checksums: Checksums | None = None,
) -> None:
    """Atomically replace `path/manifest.json`: write a temp file, fsync, os.replace, fsync
    the directory. Readers see the old manifest or the new one, never a torn one; if this
    raises before the replace, the old manifest stands."""
    blob = manifest_blob(meta, counts, commit, checksums)
    data = json.dumps(blob, indent=1, sort_keys=True, allow_nan=False).encode()
    fd, tmp = tempfile.mkstemp(dir=path, prefix=".manifest.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.replace(tmp, path / MANIFEST)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        fsync_dir(path)
