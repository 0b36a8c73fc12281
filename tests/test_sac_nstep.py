"""n-step assembly against hand computation across episode ends and truncations."""

import numpy as np
import pytest

from pia.sac.nstep import NStepAssembler

G = 0.5  # a round discount keeps the hand sums exact


def _push(asm, t, r, term=(False, False), trunc=(False, False), active=(True, True)):
    """Env i at step t observes 10 i + t, takes action t, gets reward r[i]."""
    obs = np.array([[t], [10 + t]], np.float32)
    nxt = obs + 1
    return asm.push(
        obs,
        obs.copy(),
        np.asarray(r, float),
        nxt,
        np.array(term),
        np.array(trunc),
        np.array(active),
    )


def _rows(out):
    return sorted(
        (int(e), float(o[0]), float(r), float(n[0]), float(d))
        for e, o, r, n, d in zip(
            out["env"], out["obs"], out["reward"], out["next_obs"], out["discount"], strict=True
        )
    )


@pytest.mark.parametrize("tail", ["exact", "original"])
def test_hand_computed_returns_over_ends_and_truncations(tail):
    asm = NStepAssembler(2, 1, 1, n_step=3, gamma=G, tail_discount=tail)
    tail_g = (lambda m: G**m) if tail == "exact" else (lambda m: G**3)
    assert _rows(_push(asm, 0, [1, 2])) == []
    assert _rows(_push(asm, 1, [2, 4])) == []
    # Window full: env 0 emits s0 with 1 + .5*2 + .25*4 = 3; env 1 is truncated here and
    # flushes s10 (2 + 2 + .25*8 = 6), s11 (4 + 4 = 8), s12 (8); all bootstrap from s13.
    out = _rows(_push(asm, 2, [4, 8], trunc=(False, True)))
    assert out == [
        (0, 0.0, 3.0, 3.0, G**3),
        (1, 10.0, 6.0, 13.0, G**3),
        (1, 11.0, 8.0, 13.0, tail_g(2)),
        (1, 12.0, 8.0, 13.0, tail_g(1)),
    ]
    # Env 1 resets (inactive this step, as with next-step autoreset); env 0 terminates:
    # s1: 2 + 2 + .25*1 ... rewards (2, 4, 1) -> 2 + 2 + 0.25 = 4.25, then s2: 4 + .5 = 4.5,
    # s3: 1; no bootstrap after a termination.
    out = _rows(_push(asm, 3, [1, 99], term=(True, False), active=(True, False)))
    assert out == [(0, 1.0, 4.25, 4.0, 0.0), (0, 2.0, 4.5, 4.0, 0.0), (0, 3.0, 1.0, 4.0, 0.0)]
    # Fresh episodes: nothing carries over, and the inactive step's reward 99 never appears.
    assert _rows(_push(asm, 4, [1, 1])) == []
    out = _rows(_push(asm, 5, [1, 1], term=(False, True), trunc=(True, True)))
    # Env 0 truncated after 2 steps: s4 = 1 + .5 = 1.5, s5 = 1, both bootstrap from s6.
    # Env 1 both terminated and truncated: termination wins, discount 0.
    assert out == [
        (0, 4.0, 1.5, 6.0, tail_g(2)),
        (0, 5.0, 1.0, 6.0, tail_g(1)),
        (1, 14.0, 1.5, 16.0, 0.0),
        (1, 15.0, 1.0, 16.0, 0.0),
    ]


def test_one_step_is_plain_td():
    asm = NStepAssembler(1, 1, 1, n_step=1, gamma=0.9)
    out = asm.push(
        np.zeros((1, 1)),
        np.zeros((1, 1)),
        np.array([2.0]),
        np.ones((1, 1)),
        np.array([False]),
        np.array([False]),
    )
    assert out["reward"].tolist() == [2.0]
    np.testing.assert_allclose(out["discount"], [0.9])


def test_bad_options_raise():
    with pytest.raises(ValueError, match="tail_discount"):
        NStepAssembler(1, 1, 1, 3, 0.9, tail_discount="gamma_n")
    with pytest.raises(ValueError, match="n_step"):
        NStepAssembler(1, 1, 1, 0, 0.9)
