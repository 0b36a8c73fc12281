"""pia.collect: episodes from a vector env land whole and correct in a store dataset."""

import gymnasium as gym
import numpy as np
import pytest

from pia.collect import collect
from pia.sac.nstep import NStepAssembler
from pia.store import Dataset, DatasetMeta, DatasetWriter, TransitionSampler


def _meta(**kw) -> DatasetMeta:
    base = dict(
        obs_layout="pendulum-v1",
        obs_dim=3,
        act_dim=1,
        action_semantics="torque-2nm",
        track_id="none",
        source_id="pendulum",
        policy="pd",
    )
    return DatasetMeta(**{**base, **kw})


def _pendulum(n: int, mode: str):
    return gym.make_vec(
        "Pendulum-v1",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode(mode)},
    )


def _pd(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A deterministic damping controller: depends on obs only, so both modes agree."""
    return np.clip(-0.5 * obs[:, 2:3] - 1.0 * obs[:, 1:2], -2.0, 2.0).astype(np.float32)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_episodes_are_whole_and_continuous(tmp_path, mode):
    with DatasetWriter(tmp_path / "d", _meta(track_id="T1", source_id="ode")) as w:
        stats = collect(_pendulum(3, mode), _pd, w, num_episodes=4, seed=11)
    ds = Dataset.open(tmp_path / "d")
    assert ds.meta.track_id == "T1" and ds.meta.source_id == "ode"
    assert ds.num_episodes == stats["episodes"] >= 4
    assert ds.num_transitions == stats["transitions"] == 200 * ds.num_episodes
    for i in range(ds.num_episodes):
        ep = ds.episode(i)
        assert ep["truncated"] and not ep["terminated"]  # Pendulum's 200-step time limit
        # Pendulum obs = (cos th, sin th, thdot): every stored obs is on the unit circle and
        # the recorded action is the one the policy gave for the previous obs.
        np.testing.assert_allclose(np.hypot(ep["obs"][:, 0], ep["obs"][:, 1]), 1.0, atol=1e-5)
        np.testing.assert_allclose(ep["action"], _pd(ep["obs"][:-1], None), atol=1e-6)
        # The obs after a step is consistent with the step: thdot changes by the recorded
        # torque and gravity (gymnasium pendulum: dt 0.05, g 10, m = l = 1), before clipping.
        th = np.arctan2(ep["obs"][:-1, 1], ep["obs"][:-1, 0])
        thdot = ep["obs"][:-1, 2]
        want = thdot + (3 * 10.0 / 2 * np.sin(th) + 3.0 * ep["action"][:, 0]) * 0.05
        np.testing.assert_allclose(ep["obs"][1:, 2], np.clip(want, -8, 8), atol=1e-4)


def test_both_autoreset_modes_write_the_same_dataset(tmp_path):
    fields = {}
    for mode in ("NextStep", "SameStep"):
        with DatasetWriter(tmp_path / mode, _meta()) as w:
            collect(_pendulum(2, mode), _pd, w, num_episodes=4, seed=3)
        ds = Dataset.open(tmp_path / mode)
        fields[mode] = [ds.episode(i)["obs"] for i in range(ds.num_episodes)]
    assert len(fields["NextStep"]) == len(fields["SameStep"])
    for a, b in zip(fields["NextStep"], fields["SameStep"], strict=True):
        np.testing.assert_array_equal(a, b)


def test_store_n_step_transitions_equal_the_online_assembler(tmp_path):
    """The offline sampler and the online n-step assembler build identical transitions."""
    gamma, n = 0.9, 3
    with DatasetWriter(tmp_path / "d", _meta()) as w:
        collect(_pendulum(1, "NextStep"), _pd, w, num_episodes=2, seed=5)
    ds = Dataset.open(tmp_path / "d")
    online = {}
    for i in range(ds.num_episodes):
        ep = ds.episode(i)
        asm = NStepAssembler(1, 3, 1, n, gamma)
        T = len(ep["reward"])
        for t in range(T):
            out = asm.push(
                ep["obs"][t : t + 1],
                ep["action"][t : t + 1],
                ep["reward"][t : t + 1],
                ep["obs"][t + 1 : t + 2],
                np.array([ep["terminated"] and t == T - 1]),
                np.array([ep["truncated"] and t == T - 1]),
            )
            for j in range(len(out["reward"])):
                online[out["obs"][j].tobytes()] = (
                    out["reward"][j],
                    out["discount"][j],
                    out["next_obs"][j],
                )
    assert len(online) == ds.num_transitions
    batch = TransitionSampler([ds], n_step=n, gamma=gamma).sample(np.random.default_rng(0), 256)
    for k in range(256):
        r, d, nxt = online[batch["obs"][k].tobytes()]
        np.testing.assert_allclose(batch["reward"][k], r, rtol=1e-5)
        np.testing.assert_allclose(batch["discount"][k], d, rtol=1e-6)
        np.testing.assert_array_equal(batch["next_obs"][k], nxt)


def test_budgets_and_bad_policies_are_refused(tmp_path):
    with DatasetWriter(tmp_path / "d", _meta()) as w:
        with pytest.raises(ValueError, match="num_steps or num_episodes"):
            collect(_pendulum(1, "NextStep"), _pd, w)
        with pytest.raises(ValueError, match="num_steps"):
            collect(_pendulum(1, "NextStep"), _pd, w, num_steps=0)
        with pytest.raises(ValueError, match="action"):
            collect(
                _pendulum(1, "NextStep"), lambda o, r: np.full((1, 1), np.nan), w, num_steps=300
            )
    assert Dataset.open(tmp_path / "d").num_episodes == 0
