"""Samplers over a union of datasets (different tracks and sources), without copying them.

- TransitionSampler: uniform transitions with n-step discounted returns (SAC, Table 15).
- SequenceSampler: uniform sub-sequences of H transitions inside one episode (TD-MPC2).
- BalancedSampler: ceil(b/2) from the offline buffer and ceil(b/2) from the online one
  (Algorithm 1, lines 21-23).

Every sample carries `track_id` and `source_id`, indices into vocabularies (lists of strings)
that feed the task one-hot of Sec. 3.4. Sampling is uniform over all eligible start positions
of all datasets together, as if their transitions were pushed into one buffer (Alg. 1, l. 4-6).
`obs_masks` ({source id: channels}) zeroes those observation channels in that source's
samples (the ODE signal ablations of Appendix F.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pia.store.dataset import Dataset, DatasetView
from pia.store.schema import check_mergeable, is_int

Source = Dataset | DatasetView


def _as_list(datasets) -> list[Source]:
    out = [datasets] if isinstance(datasets, Dataset | DatasetView) else list(datasets)
    if not out:
        raise ValueError("a sampler needs at least one dataset")
    for src in out:
        if not isinstance(src, Dataset | DatasetView):
            raise TypeError(f"a sampler takes Datasets or DatasetViews, got {src!r:.80}")
    _check_disjoint(out)
    return out


def _check_disjoint(sources: list[Source]) -> None:
    """No episode may be reachable through two sources: it would be drawn twice as often as
    the others, silently (the union is meant as one buffer holding each episode once)."""
    seen: dict[Path, np.ndarray] = {}
    for src in sources:
        base = src.base if isinstance(src, DatasetView) else src
        key = base.path.resolve()
        idx = src.episode_idx if isinstance(src, DatasetView) else np.arange(src.num_episodes)
        if key in seen:
            both = np.intersect1d(seen[key], idx)
            if len(both):
                raise ValueError(
                    f"{base.path}: {len(both)} episodes are given to the sampler twice "
                    f"(the same dataset, or overlapping views of it); list each once"
                )
            idx = np.union1d(seen[key], idx)
        seen[key] = idx


def _check_count(name: str, value) -> int:
    if not is_int(value) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    return int(value)


def _vocab(given: list[str] | None, seen: list[str], kind: str) -> list[str]:
    if isinstance(given, str):
        raise ValueError(f"{kind} vocabulary must be a list of ids, got the string {given!r}")
    vocab = sorted(set(seen)) if given is None else list(given)
    if len(set(vocab)) != len(vocab):
        raise ValueError(f"{kind} vocabulary has duplicates: {vocab}")
    missing = sorted(set(seen) - set(vocab))
    if missing:
        raise ValueError(
            f"{kind} ids {missing} of the datasets are not in the {kind} vocabulary {vocab}"
        )
    return vocab


@dataclass(frozen=True)
class _Index:
    """Eligible episodes of all sources: sample g in [0, total) -> (episode j, offset)."""

    source: np.ndarray  # (M,) int, which dataset
    obs_start: np.ndarray  # (M,)
    trans_start: np.ndarray  # (M,)
    length: np.ndarray  # (M,)
    terminated: np.ndarray  # (M,) bool
    starts_end: np.ndarray  # (M,) int64, cumulative number of start positions

    @classmethod
    def build(cls, sources: list[Source], span: int) -> _Index:
        parts = []
        for k, src in enumerate(sources):
            t = src.episodes
            ok = t.length >= span
            parts.append(
                (
                    np.full(int(ok.sum()), k),
                    t.obs_start[ok],
                    t.trans_start[ok],
                    t.length[ok],
                    t.terminated[ok],
                )
            )
        cols = [np.concatenate(c) for c in zip(*parts, strict=True)]
        starts = cols[3] - span + 1
        return cls(*cols, np.cumsum(starts, dtype=np.int64))

    @property
    def total(self) -> int:
        return int(self.starts_end[-1]) if len(self.starts_end) else 0

    def draw(self, rng: np.random.Generator, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        # Sorted: each dataset's samples form one contiguous block of the batch, read in
        # ascending file order (page-friendly); a batch's row order carries no meaning.
        g = np.sort(rng.integers(0, self.total, size=batch_size))  # (B,)
        j = np.searchsorted(self.starts_end, g, side="right")
        before = np.where(j > 0, self.starts_end[j - 1], 0)
        return j, g - before


def _masks(given, source_vocab: list[str], obs_dim: int) -> dict[str, np.ndarray]:
    """{source id: observation channels zeroed in its samples}, checked."""
    out = {}
    for source, channels in (given or {}).items():
        if source not in source_vocab:
            raise ValueError(
                f"obs_masks: source {source!r} is not in the vocabulary {source_vocab}"
            )
        idx = np.asarray(channels, dtype=np.int64).reshape(-1)
        if len(idx) and not (0 <= idx.min() and idx.max() < obs_dim):
            raise ValueError(f"obs_masks[{source!r}]: channels must be in [0, {obs_dim})")
        out[source] = np.unique(idx)
    return out


class _Sampler:
    span: int

    def __init__(self, datasets, track_vocab, source_vocab, obs_masks=None):
        self.sources = _as_list(datasets)
        metas = [s.meta for s in self.sources]
        check_mergeable(metas, [s.label for s in self.sources])
        self.meta = metas[0]
        self.track_vocab = _vocab(track_vocab, [m.track_id for m in metas], "track")
        self.source_vocab = _vocab(source_vocab, [m.source_id for m in metas], "source")
        self._track_of = np.array([self.track_vocab.index(m.track_id) for m in metas], np.int32)
        self._source_of = np.array([self.source_vocab.index(m.source_id) for m in metas], np.int32)
        self.obs_masks = _masks(obs_masks, self.source_vocab, self.meta.obs_dim)
        self._zeroed = [self.obs_masks.get(m.source_id) for m in metas]
        self._index = _Index.build(self.sources, self.span)

    def refresh(self) -> bool:
        """Pick up episodes committed since the last call (growing online buffer)."""
        changed = any([s.refresh() for s in self.sources])
        if changed:
            self._index = _Index.build(self.sources, self.span)
        return changed

    @property
    def num_items(self) -> int:
        """Number of distinct samples (start positions) the sampler draws from."""
        return self._index.total

    def _draw(self, rng: np.random.Generator, batch_size: int):
        batch_size = _check_count("batch_size", batch_size)
        if self._index.total == 0:
            labels = [s.label for s in self.sources]
            raise ValueError(f"no episode with >= {self.span} transitions in {labels}")
        j, off = self._index.draw(rng, batch_size)
        ix = self._index
        src = ix.source[j]
        ids = {"track_id": self._track_of[src], "source_id": self._source_of[src]}
        return j, off, src, ids

    def _blocks(self, src: np.ndarray):
        """(dataset index, dataset, slice of the batch) per dataset present; `src` sorted."""
        ks = np.unique(src)
        bounds = np.searchsorted(src, ks), np.searchsorted(src, ks, side="right")
        for k, a, b in zip(ks, *bounds, strict=True):
            yield int(k), self.sources[k], slice(int(a), int(b))

    def _mask(self, k: int, part: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Dataset k's block with the channels of its source's mask set to 0 (its arrays
        are fancy-indexed copies, never the dataset's own memory)."""
        zeroed = self._zeroed[k]
        if zeroed is not None and len(zeroed):
            for key in ("obs", "next_obs"):
                if key in part:
                    part[key][..., zeroed] = 0
        return part


def _stack(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate per-dataset blocks (no copy when the batch comes from one dataset)."""
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


class TransitionSampler(_Sampler):
    """Uniform transitions with n-step returns inside the episode.

    sample(rng, B) -> obs (B, D), action (B, A), reward (B,) = sum_{i<m} gamma^i r_{t+i},
    discount (B,) = gamma^m (0 if the episode terminated within the m steps; truncation
    bootstraps), next_obs (B, D) = o_{t+m}, track_id (B,), source_id (B,) int32;
    m = min(n_step, steps left in the episode).
    """

    def __init__(
        self,
        datasets,
        n_step: int = 1,
        gamma: float = 0.99,
        track_vocab=None,
        source_vocab=None,
        obs_masks=None,
    ):
        n_step = _check_count("n_step", n_step)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.n_step, self.gamma, self.span = int(n_step), float(gamma), 1
        super().__init__(datasets, track_vocab, source_vocab, obs_masks)

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        j, off, src, ids = self._draw(rng, batch_size)
        ix, n = self._index, self.n_step
        m = np.minimum(n, ix.length[j] - off)  # (B,) rewards summed, >= 1
        steps = np.arange(n)
        powers = self.gamma**steps  # (n,)
        parts = []
        for k, ds, rows in self._blocks(src):
            t = ix.trans_start[j[rows]] + off[rows]  # (b,) transition row
            o = ix.obs_start[j[rows]] + off[rows]  # (b,) obs row of o_t
            mm = m[rows]
            r_rows = t[:, None] + np.minimum(steps, mm[:, None] - 1)  # (b, n), clipped inside
            r = ds.reward[r_rows].astype(np.float64) * (steps < mm[:, None])  # (b, n)
            part = {
                "obs": ds.obs[o],
                "action": ds.action[t],
                "reward": (r @ powers).astype(np.float32),
                "next_obs": ds.obs[o + mm],
            }
            parts.append(self._mask(k, part))
        out = _stack(parts)
        ends = ix.terminated[j] & (off + m == ix.length[j])
        out["discount"] = np.where(ends, 0.0, self.gamma**m).astype(np.float32)
        return {**out, **ids}


class SequenceSampler(_Sampler):
    """Uniform sub-sequences of `horizon` transitions strictly inside one episode.

    sample(rng, B) -> obs (B, H+1, D), action (B, H, A), reward (B, H), terminated (B, H)
    (true only at the episode's final transition if it terminated), track_id (B,),
    source_id (B,) int32. Episodes shorter than H are skipped.
    """

    def __init__(self, datasets, horizon: int, track_vocab=None, source_vocab=None, obs_masks=None):
        horizon = _check_count("horizon", horizon)
        self.horizon = self.span = int(horizon)
        super().__init__(datasets, track_vocab, source_vocab, obs_masks)

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        j, off, src, ids = self._draw(rng, batch_size)
        ix, H = self._index, self.horizon
        parts = []
        for k, ds, rows in self._blocks(src):
            o = (ix.obs_start[j[rows]] + off[rows])[:, None] + np.arange(H + 1)  # (b, H+1)
            t = (ix.trans_start[j[rows]] + off[rows])[:, None] + np.arange(H)  # (b, H)
            part = {"obs": ds.obs[o], "action": ds.action[t], "reward": ds.reward[t]}
            parts.append(self._mask(k, part))
        out = _stack(parts)
        last = (off + H == ix.length[j])[:, None] & (np.arange(H) == H - 1)  # (B, H)
        out["terminated"] = last & ix.terminated[j][:, None]
        return {**out, **ids}


class BalancedSampler:
    """Each batch: ceil(b * fraction) offline + ceil(b * (1 - fraction)) online samples,
    concatenated offline first (Algorithm 1, lines 21-23; with fraction 0.5 and odd b the
    batch has b + 1 rows, as in the paper)."""

    def __init__(self, offline_sampler: _Sampler, online_sampler: _Sampler, fraction: float = 0.5):
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must be in (0, 1), got {fraction}")
        off, on = offline_sampler, online_sampler
        if type(off) is not type(on):
            raise ValueError(f"offline is a {type(off).__name__}, online a {type(on).__name__}")
        for name in ("n_step", "gamma", "horizon", "track_vocab", "source_vocab"):
            if getattr(off, name, None) != getattr(on, name, None):
                raise ValueError(
                    f"offline and online samplers differ in {name} "
                    f"({getattr(off, name)!r} vs {getattr(on, name)!r}); pass the "
                    f"same vocabularies to both"
                )
        check_mergeable([off.meta, on.meta], ["offline", "online"])
        self.offline, self.online, self.fraction = off, on, float(fraction)

    def refresh(self) -> bool:
        return any([self.offline.refresh(), self.online.refresh()])

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        a = self.offline.sample(rng, math.ceil(batch_size * self.fraction - 1e-9))
        b = self.online.sample(rng, math.ceil(batch_size * (1.0 - self.fraction) - 1e-9))
        return {k: np.concatenate([a[k], b[k]]) for k in a}
