"""Samplers over a union of datasets: every sample is checked against the episode it came
from (decoded from obs channels 0-2: dataset tag, episode, step) with plain-loop reference
computations."""

from __future__ import annotations

import numpy as np
import pytest
from test_store_helpers import episode, meta, write

from pia.store import (
    BalancedSampler,
    Dataset,
    DatasetWriter,
    SequenceSampler,
    TransitionSampler,
    subsample,
)

A_LENGTHS = [5, 1, 17, 2, 9, 3]  # episodes 2 and 5 terminate (every third)
B_LENGTHS = [12, 4, 30]


@pytest.fixture
def two(tmp_path):
    a = Dataset.open(write(tmp_path / "a", A_LENGTHS, tag=0, track="SIL", source="ode"))
    b = Dataset.open(write(tmp_path / "b", B_LENGTHS, tag=1, track="RBR", source="target"))
    return a, b


def _where(batch_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    o = batch_obs.astype(np.int64)
    return o[..., 0], o[..., 1], o[..., 2]  # tag, episode, step


def test_transition_sampler_n_step_matches_a_plain_loop(two):
    gamma, n = 0.9, 3
    s = TransitionSampler(list(two), n_step=n, gamma=gamma)
    assert s.track_vocab == ["RBR", "SIL"] and s.source_vocab == ["ode", "target"]
    batch = s.sample(np.random.default_rng(1), 512)
    assert batch["obs"].shape == (512, 6) and batch["discount"].dtype == np.float32
    tags, eps, steps = _where(batch["obs"])
    for k in range(512):
        ds, i, t = two[tags[k]], eps[k], steps[k]
        ep = ds.episode(i)
        T = len(ep["reward"])
        m = min(n, T - t)
        ret = sum(gamma**j * float(ep["reward"][t + j]) for j in range(m))
        terminal = ep["terminated"] and t + m == T
        np.testing.assert_allclose(batch["reward"][k], ret, rtol=1e-6, atol=1e-6)
        assert batch["discount"][k] == pytest.approx(0.0 if terminal else gamma**m)
        np.testing.assert_array_equal(batch["next_obs"][k], ep["obs"][t + m])
        np.testing.assert_array_equal(batch["action"][k], ep["action"][t])
        assert s.track_vocab[batch["track_id"][k]] == ds.meta.track_id
        assert s.source_vocab[batch["source_id"][k]] == ds.meta.source_id
    assert (batch["discount"] == 0).any() and (batch["discount"] < gamma**n + 1e-6).any()


def test_transition_sampler_is_uniform_over_the_union(two):
    s = TransitionSampler(list(two))
    total = sum(A_LENGTHS) + sum(B_LENGTHS)
    draws = 200 * total
    b = s.sample(np.random.default_rng(2), draws)
    tags, eps, steps = _where(b["obs"])
    keys = tags * 10_000 + eps * 100 + steps
    _, counts = np.unique(keys, return_counts=True)
    assert len(counts) == total  # every transition reachable, the final obs never a start
    # Binomial(draws, 1/total): 5 standard deviations around the mean of 200.
    assert np.abs(counts - 200).max() < 5 * np.sqrt(200), counts


def test_same_seed_same_batch(two):
    s = SequenceSampler(list(two), horizon=3)
    x = s.sample(np.random.default_rng(7), 64)
    y = s.sample(np.random.default_rng(7), 64)
    for k in x:
        np.testing.assert_array_equal(x[k], y[k])


def test_sequence_sampler_stays_inside_one_episode(two):
    H = 4
    s = SequenceSampler(list(two), horizon=H)
    b = s.sample(np.random.default_rng(3), 400)
    assert b["obs"].shape == (400, H + 1, 6) and b["action"].shape == (400, H, 3)
    tags, eps, steps = _where(b["obs"])
    assert (tags == tags[:, :1]).all() and (eps == eps[:, :1]).all()
    np.testing.assert_array_equal(steps, steps[:, :1] + np.arange(H + 1))
    for k in range(400):
        ds, i, t0 = two[tags[k, 0]], eps[k, 0], steps[k, 0]
        ep = ds.episode(i)
        T = len(ep["reward"])
        assert T >= H and t0 + H <= T
        np.testing.assert_array_equal(b["action"][k], ep["action"][t0 : t0 + H])
        np.testing.assert_array_equal(b["reward"][k], ep["reward"][t0 : t0 + H])
        want = np.zeros(H, bool)
        want[-1] = ep["terminated"] and t0 + H == T
        np.testing.assert_array_equal(b["terminated"][k], want)
        assert s.track_vocab[b["track_id"][k]] == ds.meta.track_id
    assert b["terminated"].any()
    short = {(0, 1), (0, 3), (0, 5)}  # A's episodes with fewer than H transitions
    assert not short & set(zip(tags[:, 0].tolist(), eps[:, 0].tolist(), strict=True))


def test_sequence_sampler_errors_when_no_episode_is_long_enough(two):
    with pytest.raises(ValueError, match="no episode with >= 31 transitions"):
        SequenceSampler(list(two), horizon=31).sample(np.random.default_rng(0), 2)


def test_vocabularies(two):
    vocab = ["SIL", "RBR", "IND"]
    s = TransitionSampler(list(two), track_vocab=vocab, source_vocab=["target", "ode"])
    b = s.sample(np.random.default_rng(0), 256)
    tags = _where(b["obs"])[0]
    np.testing.assert_array_equal(b["track_id"], np.where(tags == 0, 0, 1))
    np.testing.assert_array_equal(b["source_id"], np.where(tags == 0, 1, 0))
    with pytest.raises(ValueError, match=r"track ids \['RBR'\].*not in the track vocabulary"):
        TransitionSampler(list(two), track_vocab=["SIL"])


@pytest.mark.parametrize(
    ("field", "value"),
    [("obs_layout", "other-6-v1"), ("action_semantics", "absolute-v1"), ("act_dim", 2)],
)
def test_merging_incompatible_datasets_names_the_field(tmp_path, two, field, value):
    kw = {field: value}
    if field == "act_dim":
        other = tmp_path / "c"
        with DatasetWriter(other, meta(act_dim=2)) as w:
            obs, action, reward = episode(2, 0, 4, 0)
            w.add_episode(obs, action[:, :2], reward, False, True)
    else:
        other = write(tmp_path / "c", [4], tag=2, **kw)
    with pytest.raises(ValueError, match=f"cannot merge datasets: {field} differs"):
        TransitionSampler([two[0], Dataset.open(other)])


def test_balanced_sampler_half_offline_half_online(two):
    vocab = dict(track_vocab=["RBR", "SIL"], source_vocab=["ode", "target"])
    off = SequenceSampler(two[0], horizon=2, **vocab)
    on = SequenceSampler(two[1], horizon=2, **vocab)
    b = BalancedSampler(off, on).sample(np.random.default_rng(0), 9)
    tags = _where(b["obs"])[0][:, 0]
    np.testing.assert_array_equal(tags, [0] * 5 + [1] * 5)  # ceil(9/2) each, Alg. 1 l. 21-22
    b = BalancedSampler(off, on).sample(np.random.default_rng(0), 8)
    np.testing.assert_array_equal(_where(b["obs"])[0][:, 0], [0] * 4 + [1] * 4)
    with pytest.raises(ValueError, match="track_vocab"):
        BalancedSampler(SequenceSampler(two[0], horizon=2), SequenceSampler(two[1], horizon=2))
    with pytest.raises(ValueError, match="horizon"):
        BalancedSampler(off, SequenceSampler(two[1], horizon=3, **vocab))


def test_subsample_by_whole_episodes_seeded_and_nested(tmp_path):
    ds = Dataset.open(write(tmp_path / "d", [3 + i % 5 for i in range(40)]))
    views = {f: subsample(ds, f, seed=5) for f in (0.25, 0.5, 0.75, 1.0)}
    assert [v.num_episodes for v in views.values()] == [10, 20, 30, 40]
    assert set(views[0.25].episode_idx) <= set(views[0.5].episode_idx)
    np.testing.assert_array_equal(views[0.5].episode_idx, subsample(ds, 0.5, 5).episode_idx)
    assert not np.array_equal(views[0.5].episode_idx, subsample(ds, 0.5, 6).episode_idx)
    v = views[0.25]
    assert v.num_transitions == sum(3 + i % 5 for i in v.episode_idx)
    np.testing.assert_array_equal(v.episode(1)["obs"], ds.episode(v.episode_idx[1])["obs"])
    b = TransitionSampler(v).sample(np.random.default_rng(0), 500)
    assert set(_where(b["obs"])[1].tolist()) == set(v.episode_idx.tolist())
    nested = subsample(v, 0.5, seed=1)
    assert set(nested.episode_idx) <= set(v.episode_idx) and nested.num_episodes == 5
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="fraction"):
            subsample(ds, bad, 0)


def test_growing_dataset_refresh(tmp_path):
    w = DatasetWriter(tmp_path / "online", meta(), chunk_transitions=8)
    w.add_episode(*episode(0, 0, 6, 0), terminated=False, truncated=True)
    ds = Dataset.open(tmp_path / "online")
    s = SequenceSampler(ds, horizon=3)
    assert s.num_items == 4 and not s.refresh()
    w.add_episode(*episode(0, 1, 20, 0), terminated=True, truncated=False)  # grows the files
    w.start_episode(episode(0, 2, 5, 0)[0][0])  # open, so not visible
    assert s.refresh() and ds.num_episodes == 2 and s.num_items == 4 + 18
    b = s.sample(np.random.default_rng(0), 300)
    assert set(_where(b["obs"])[1][:, 0].tolist()) == {0, 1}
    np.testing.assert_array_equal(ds.episode(1)["obs"], episode(0, 1, 20, 0)[0])
    w.close()


@pytest.mark.parametrize("kind", ["transition", "sequence"])
def test_obs_masks_zero_the_channels_of_one_source_only(two, kind):
    """Appendix F.4's masks: the 'ode' samples lose channels 3-4 (obs and next_obs), the
    target's keep everything, and the datasets' own arrays are untouched."""
    make = (
        (lambda **kw: TransitionSampler(list(two), n_step=2, **kw))
        if kind == "transition"
        else (lambda **kw: SequenceSampler(list(two), horizon=2, **kw))
    )
    plain = make().sample(np.random.default_rng(0), 256)
    masked = make(obs_masks={"ode": [4, 3]}).sample(np.random.default_rng(0), 256)
    before = np.array(two[0].obs)
    for key in ("obs", "next_obs") if kind == "transition" else ("obs",):
        ode = _where(plain[key])[0] == 0  # tag 0: dataset a, source 'ode'
        assert ode.any() and (~ode).any()
        np.testing.assert_array_equal(masked[key][ode][..., 3:5], 0.0)
        assert np.abs(plain[key][ode][..., 3:5]).min() > 0  # they were not zero before
        np.testing.assert_array_equal(masked[key][ode][..., :3], plain[key][ode][..., :3])
        np.testing.assert_array_equal(masked[key][ode][..., 5:], plain[key][ode][..., 5:])
        np.testing.assert_array_equal(masked[key][~ode], plain[key][~ode])
    for key in plain:
        if key not in ("obs", "next_obs"):
            np.testing.assert_array_equal(masked[key], plain[key], err_msg=key)
    np.testing.assert_array_equal(np.array(two[0].obs), before)
    with pytest.raises(ValueError, match="source 'sim' is not in the vocabulary"):
        make(obs_masks={"sim": [3]})
    with pytest.raises(ValueError, match=r"channels must be in \[0, 6\)"):
        make(obs_masks={"ode": [6]})
