from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from pia import checkpoint


def test_round_trip_params_and_optimizer_state(tmp_path):
    params = {"w": jnp.arange(6.0).reshape(2, 3), "b": jnp.zeros(3), "key": jax.random.PRNGKey(3)}
    opt_state = optax.adam(1e-3).init({"w": params["w"], "b": params["b"]})
    tree = {"params": params, "opt": opt_state, "step": jnp.int32(7)}
    checkpoint.save(tmp_path / "ckpt", tree, {"config": {"lr": 1e-3}})
    back = checkpoint.load(tmp_path / "ckpt", tree)
    for a, b in zip(jax.tree_util.tree_leaves(tree), jax.tree_util.tree_leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert checkpoint.load_meta(tmp_path / "ckpt")["config"] == {"lr": 1e-3}


def test_shape_mismatch_names_the_array(tmp_path):
    checkpoint.save(tmp_path / "c", {"w": jnp.zeros((2, 3))}, {})
    with pytest.raises(ValueError, match="'w'|w"):
        checkpoint.load(tmp_path / "c", {"w": jnp.zeros((3, 3))})


def _saved(tmp_path):
    tree = {"w": jnp.arange(4096.0).reshape(64, 64), "b": jnp.ones(3)}
    checkpoint.save(tmp_path / "c", tree, {"step": 3})
    return tmp_path / "c", tree


def _flip_middle(raw: bytes) -> bytes:
    out = bytearray(raw)
    out[len(out) // 2] ^= 0xFF  # inside the 32 KiB of 'w'
    return bytes(out)


@pytest.mark.parametrize(
    "damage",
    [lambda raw: b"", lambda raw: raw[: len(raw) // 2], lambda raw: raw[:-30], _flip_middle],
    ids=["empty", "truncated", "central-directory-cut", "bit-flip"],
)
def test_damaged_arrays_are_refused_naming_the_file(tmp_path, damage):
    path, tree = _saved(tmp_path)
    npz = path.with_suffix(".npz")
    npz.write_bytes(damage(npz.read_bytes()))
    with pytest.raises(ValueError, match=f"{npz}: checkpoint arrays are unreadable"):
        checkpoint.load(path, tree)


@pytest.mark.parametrize("text", ["", '{"step": 3', "\x00\x01binary", "[1, 2]"])
def test_damaged_metadata_is_refused_naming_the_file(tmp_path, text):
    path, _ = _saved(tmp_path)
    path.with_suffix(".json").write_text(text)
    with pytest.raises(ValueError, match=f"{path.with_suffix('.json')}: checkpoint metadata"):
        checkpoint.load_meta(path)


def test_code_commit_names_this_checkout_or_says_unknown():
    import re
    import subprocess

    got = checkpoint.code_commit()
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?|unknown", got), got
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(checkpoint.__file__).parent,
        )
    except (OSError, subprocess.CalledProcessError):
        assert got == "unknown"
        return
    assert got.removesuffix("-dirty") == head.stdout.strip()
