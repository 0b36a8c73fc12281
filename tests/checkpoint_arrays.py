"""The arrays of a checkpoint as a dict, for the tests that compare checkpoints bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def checkpoint_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of checkpoint `path` (its .npz, read without pickle), by key."""
    with np.load(Path(path).with_suffix(".npz"), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
