"""What the store checks about its field files, for readers and writers alike.

Only the committed prefix of a file matters: its 128-byte header and the rows the manifest
counts. Bytes past it are uncommitted scratch (capacity of a growing file, or rows a writer
wrote before it crashed, ahead of the manifest); readers ignore them and a writer overwrites
them. Everything else is damage, refused with a DatasetError naming the file: a file shorter
than its committed bytes, a header that disagrees with the schema or counts fewer rows than
are committed, or committed bytes whose crc32 differs from the manifest's
(reference/store.md, "Integrity").
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pia.store.schema import (
    NPY_HEADER_BYTES,
    DatasetError,
    DatasetFileMissing,
    FieldSpec,
    read_npy_header,
    row_bytes,
)


@dataclass(frozen=True)
class FieldFile:
    """A field file that passed `check_field`."""

    spec: FieldSpec
    file: Path
    rows: int
    """Committed rows (from the manifest)."""
    header_rows: int
    """Rows the `.npy` header announces (>= rows)."""
    size: int
    """Bytes on disk (>= header + committed bytes)."""

    @property
    def row_bytes(self) -> int:
        return row_bytes(self.spec)

    @property
    def data_bytes(self) -> int:
        """Committed data bytes (after the header)."""
        return self.rows * self.row_bytes

    @property
    def capacity(self) -> int:
        """Rows both announced by the header and present on disk."""
        return min(self.header_rows, (self.size - NPY_HEADER_BYTES) // self.row_bytes)


def check_field(path: Path, spec: FieldSpec, rows: int) -> FieldFile:
    """Check that `path/<spec.file>` holds `rows` committed rows of the schema's array."""
    file = path / spec.file
    if not file.exists():
        hint = " (nothing is committed yet: a DatasetWriter recreates it)" if rows == 0 else ""
        raise DatasetFileMissing(
            f"{file}: missing (the manifest lists field {spec.name!r} with {rows} committed "
            f"rows){hint}"
        )
    if not file.is_file():
        raise DatasetError(f"{file}: not a regular file")
    dtype, shape, offset = read_npy_header(file)
    if offset != NPY_HEADER_BYTES:
        raise DatasetError(
            f"{file}: .npy header is {offset} bytes, the store writes {NPY_HEADER_BYTES}"
        )
    if dtype != np.dtype(spec.dtype) or len(shape) == 0 or tuple(shape[1:]) != spec.row_shape:
        raise DatasetError(
            f"{file}: array is {dtype} with rows of {tuple(shape[1:])}, manifest "
            f"says {np.dtype(spec.dtype)} with rows of {spec.row_shape}"
        )
    if shape[0] < rows:
        raise DatasetError(
            f"{file}: has {shape[0]} rows, manifest commits {rows} (truncated or replaced)"
        )
    size = os.path.getsize(file)
    need = NPY_HEADER_BYTES + rows * row_bytes(spec)
    if size < need:
        raise DatasetError(
            f"{file}: truncated, {size} bytes on disk, the manifest commits {need} "
            f"({NPY_HEADER_BYTES}-byte header + {rows} rows x {row_bytes(spec)} B): committed "
            f"rows are lost; restore the dataset from a copy"
        )
    return FieldFile(spec, file, rows, int(shape[0]), size)


def extend_blocks(
    blocks: tuple[int, ...], done: int, data: bytes | memoryview, block: int
) -> tuple[int, ...]:
    """Block crc32s after appending `data` to `done` bytes already covered by `blocks`."""
    out, view, pos = list(blocks), memoryview(data).cast("B"), done
    while len(view):
        inside = pos % block
        take = min(block - inside, len(view))
        if inside == 0:
            out.append(zlib.crc32(view[:take]))
        else:
            out[-1] = zlib.crc32(view[:take], out[-1])
        view, pos = view[take:], pos + take
    return tuple(out)


def read_data(ff: FieldFile, start: int, stop: int) -> bytes:
    """Data bytes [start, stop) of the file (offsets after the header)."""
    with open(ff.file, "rb") as f:
        f.seek(NPY_HEADER_BYTES + start)
        data = f.read(stop - start)
    if len(data) != stop - start:  # the file shrank since it was checked
        raise DatasetError(f"{ff.file}: truncated while being read")
    return data


def file_blocks(ff: FieldFile, block: int) -> tuple[int, ...]:
    """Block crc32s of the committed bytes as they are on disk."""
    blocks: tuple[int, ...] = ()
    for start in range(0, ff.data_bytes, block):
        stop = min(start + block, ff.data_bytes)
        blocks = extend_blocks(blocks, start, read_data(ff, start, stop), block)
    return blocks


def verify_blocks(ff: FieldFile, expected: tuple[int, ...], block: int, data=None) -> None:
    """DatasetError naming the first block of committed bytes (`data`, else read from the
    file) whose crc32 differs from the manifest's."""
    for k, want in enumerate(expected):
        start, stop = k * block, min((k + 1) * block, ff.data_bytes)
        chunk = data[start:stop] if data is not None else read_data(ff, start, stop)
        if zlib.crc32(chunk) != want:
            rb = ff.row_bytes
            raise DatasetError(
                f"{ff.file}: checksum mismatch in block {k} (data bytes {start}..{stop}, rows "
                f"{start // rb}..{-(-stop // rb) - 1}): committed data were changed on disk"
            )
