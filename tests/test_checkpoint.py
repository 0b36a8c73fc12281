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
