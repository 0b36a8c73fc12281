"""What a stage consumed: a dataset's committed counts and a content fingerprint, cheap for
large datasets, so a resumed stage can refuse data that changed under it.

The fingerprint is the SHA-256 of the manifest's metadata and committed counts, then, for
each field file in schema order, its committed byte length and bytes of its committed rows:
all of them when they are at most `WHOLE_BYTES`, else the first and last `EDGE_BYTES` plus
`SAMPLES` blocks of `SAMPLE_BYTES` at evenly spaced offsets. The windows depend only on the
committed length, so the same committed data gives the same fingerprint whatever the file's
preallocated tail holds. It reads at most ~200 KiB per field file: any append, truncation or
rewrite of the per-episode tables (always hashed whole up to ~100k episodes) is caught; a
change inside a large obs/action file between sampled blocks is not (a deliberate trade).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

WHOLE_BYTES = 1 << 20
EDGE_BYTES = 1 << 16
SAMPLE_BYTES = 1 << 12
SAMPLES = 16


def windows(length: int) -> list[tuple[int, int]]:
    """(start, size) byte windows hashed of a field whose committed rows span `length` bytes."""
    if length <= WHOLE_BYTES:
        return [(0, length)]
    step = (length - SAMPLE_BYTES) // (SAMPLES + 1)
    middle = [(k * step, SAMPLE_BYTES) for k in range(1, SAMPLES + 1)]
    return [(0, EDGE_BYTES), *middle, (length - EDGE_BYTES, EDGE_BYTES)]


def dataset_record(path: Path) -> dict[str, Any]:
    """{"episodes", "transitions", "fingerprint"} of the dataset at `path` as committed now."""
    import numpy as np

    from pia.store.schema import field_table, read_manifest, read_npy_header

    meta, counts, _ = read_manifest(path)
    h = hashlib.sha256()
    head = {"meta": meta.to_json(), "episodes": counts.episodes, "transitions": counts.transitions}
    h.update(json.dumps(head, sort_keys=True).encode())
    for spec in field_table(meta):
        file = path / spec.file
        dtype, _, offset = read_npy_header(file)
        length = counts.rows(spec.axis) * dtype.itemsize * int(np.prod(spec.row_shape))
        h.update(f"{spec.name}:{length};".encode())
        with open(file, "rb") as f:
            for start, size in windows(length):
                f.seek(offset + start)
                h.update(f.read(size))
    return {
        "episodes": counts.episodes,
        "transitions": counts.transitions,
        "fingerprint": f"sha256:{h.hexdigest()}",
    }


def describe_change(path: Path, recorded: dict[str, Any], now: dict[str, Any]) -> str | None:
    """None if `now` matches `recorded` (a `dataset_record`), else what changed, in words."""
    if recorded["episodes"] != now["episodes"]:
        verb = "appended" if now["episodes"] > recorded["episodes"] else "removed"
        return (
            f"{path} held {recorded['episodes']} committed episodes when recorded and holds "
            f"{now['episodes']} now (episodes were {verb})"
        )
    if recorded["transitions"] != now["transitions"]:
        return (
            f"{path} held {recorded['transitions']} committed transitions when recorded and "
            f"holds {now['transitions']} now (same episode count: the dataset was rewritten)"
        )
    if recorded["fingerprint"] != now["fingerprint"]:
        return (
            f"{path}: same counts, but its content fingerprint changed from "
            f"{recorded['fingerprint'][:19]}… to {now['fingerprint'][:19]}… (the data was "
            "rewritten)"
        )
    return None


def digest(blob: Any) -> str:
    """sha256 of a JSON value with sorted keys: names a config or a buffer listing."""
    text = json.dumps(blob, sort_keys=True, default=float)
    return f"sha256:{hashlib.sha256(text.encode()).hexdigest()}"
