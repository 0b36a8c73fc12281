"""Checkpoints as open files: a JSON sidecar (config, versions, step counters) and one `.npz`
of arrays keyed by their pytree path. Loading never unpickles (`allow_pickle=False`)."""

from __future__ import annotations

import json
import os
import platform
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np


def _key_str(path) -> str:
    import jax

    return "/".join(str(jax.tree_util.keystr((p,))).strip("[]'.") for p in path) or "root"


def cpu_model() -> str:
    """The processor's model name (Linux: /proc/cpuinfo), else platform's best guess: float
    results differ in the last bits between CPU kinds (reference/porting.md, Across CPUs),
    so provenance names it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def versions() -> dict[str, str]:
    """Versions (and the CPU) that a checkpoint or golden file records for provenance."""
    import jax
    import optax

    import pia

    return {
        "pia": pia.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "optax": optax.__version__,
        "cpu": cpu_model(),
    }


def git_commit(cwd: str | Path | None = None) -> str:
    """The checkout's HEAD commit (provenance of golden files), or "unknown" outside git."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def code_commit() -> str:
    """HEAD of the checkout holding this package, + '-dirty' with local edits under pia/
    (provenance of results: cell.json, identified parameter files), 'unknown' outside git."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    head = git_commit(root)
    if head == "unknown":
        return head
    try:
        out = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "pia"],
                             capture_output=True, text=True, check=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return head
    return head + ("-dirty" if out.stdout.strip() else "")


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save(path: str | Path, tree: Any, meta: dict) -> None:
    """Write `tree` (any JAX pytree of arrays) to `path`.npz and `meta` to `path`.json.

    Both files are replaced atomically, arrays first, so a crash leaves the previous
    checkpoint or the new one, never a mix that loads.
    """
    import jax

    path = Path(path)
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    arrays = {_key_str(p): np.asarray(v) for p, v in leaves}
    if len(arrays) != len(leaves):
        raise ValueError("pytree paths are not unique after flattening")
    _atomic_write(path.with_suffix(".npz"), lambda f: np.savez(f, **arrays))
    _write_meta(path, {**meta, "versions": versions(), "num_arrays": len(arrays)})


def _write_meta(path: Path, meta: dict) -> None:
    blob = json.dumps(meta, indent=2, sort_keys=True, default=str).encode()
    _atomic_write(path.with_suffix(".json"), lambda f: f.write(blob))


def copy(src: str | Path, dst: str | Path, meta: dict) -> None:
    """Checkpoint `src`'s arrays as checkpoint `dst`, with `meta` as its sidecar (the
    source's, with the fields the copy changes): atomic, arrays first, as `save`."""
    import shutil

    src, dst = Path(src), Path(dst)
    with open(src.with_suffix(".npz"), "rb") as arrays:
        _atomic_write(dst.with_suffix(".npz"), lambda f: shutil.copyfileobj(arrays, f))
    _write_meta(dst, meta)


def load_meta(path: str | Path) -> dict:
    """The JSON sidecar of a checkpoint; ValueError naming the file if it is not a JSON
    object (truncated, empty, binary garbage)."""
    path = Path(path).with_suffix(".json")
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint metadata at {path}")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: checkpoint metadata is not valid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: checkpoint metadata must be a JSON object")
    return meta


def _read_arrays(path: Path, keys: list[str]) -> dict[str, np.ndarray]:
    """The arrays `keys` of an `.npz` that are present, read whole (the zip CRC of each is
    checked then); ValueError naming the file if it is truncated, empty or damaged."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in keys if k in data}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as err:
        raise ValueError(
            f"{path}: checkpoint arrays are unreadable ({type(err).__name__}: {err}); the file "
            "is truncated or damaged: restore it, or delete this checkpoint (both files) to "
            "redo its stage"
        ) from None


def load(path: str | Path, template: Any) -> Any:
    """Read arrays saved by `save` into the structure of `template` (same pytree shape).

    Raises ValueError naming the first array that is missing or has another shape/dtype.
    """
    import jax

    path = Path(path).with_suffix(".npz")
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint arrays at {path}")
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    data = _read_arrays(path, [_key_str(p) for p, _ in leaves])
    out = []
    for p, ref in leaves:
        key = _key_str(p)
        if key not in data:
            raise ValueError(f"{path}: array {key!r} missing (checkpoint from another config?)")
        arr = data[key]
        ref = np.asarray(ref)
        if arr.shape != ref.shape or arr.dtype != ref.dtype:
            raise ValueError(
                f"{path}: array {key!r} is {arr.dtype}{arr.shape}, expected {ref.dtype}{ref.shape}"
            )
        out.append(arr)
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in out])


def save_agent(
    path: str | Path, state: Any, cfg: Any, fmt: str, dims: tuple[int, int], extra: dict | None
) -> None:
    """`save` of an agent's whole state with the sidecar every agent writes: its format tag,
    config (`cfg.to_dict()`), observation and action sizes and update counter, plus `extra`."""
    obs_dim, act_dim = dims
    meta = {
        "format": fmt,
        "config": cfg.to_dict(),
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "step": int(state.step),
        **(extra or {}),
    }
    save(path, state, meta)


def load_agent(path: str | Path, fmt: str, config_cls: type, init: Any) -> tuple[Any, Any]:
    """Inverse of `save_agent`: (state, config). `init(key, cfg, obs_dim, act_dim)` builds the
    template the arrays are read into; a checkpoint of another format is a ValueError naming
    the file and both formats."""
    import jax

    meta = load_meta(path)
    if meta.get("format") != fmt:
        raise ValueError(f"{path}: format {meta.get('format')!r}, expected {fmt!r}")
    cfg = config_cls.from_dict(meta["config"])
    template = init(jax.random.PRNGKey(0), cfg, int(meta["obs_dim"]), int(meta["act_dim"]))
    return load(path, template), cfg
