"""Golden rollouts of the racing environment (golden/env/, written by
`reference/golden_env.py --regen`): replay the stored actions open loop and compare
observations, rewards, terminated/truncated and infos at every step within the sidecar's
tolerances; and show that the comparison catches a car that is not the golden one."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from pia.dynamics._car import STATE_FIELDS

ROOT = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("golden_env", ROOT / "reference/golden_env.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclass looks its module up there
    spec.loader.exec_module(mod)
    return mod


ge = _generator()
CASES = {c.name: c for c in ge.CASES}
PROBE = CASES["redwood_ode_random"]
"""The case the failure tests perturb: ODE (state column X_m), moving from step 0."""


def _line(msg: str, key: str) -> str:
    """The line of a mismatch report about `key` ('' if none)."""
    return next((x for x in msg.splitlines() if x.startswith(f"{key}: ")), "")


@pytest.fixture(scope="module")
def probe() -> tuple[dict, dict]:
    return ge.load(PROBE)


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_rollout(name):
    case = CASES[name]
    meta, golden = ge.load(case)
    assert meta["format"] == ge.FORMAT and meta["case"]["name"] == name
    core = ge.make_env(case).core
    assert meta["params_digest"] == core.dynamics.params_digest(), "other parameters: --regen"
    assert meta["track"]["digest"] == ge.track_digest(core.track), "track changed: --regen"
    assert {k: list(v.shape) for k, v in golden.items()} == {
        k: v["shape"] for k, v in meta["arrays"].items()
    }
    msg = ge.mismatch(golden, ge.replay(case, golden), meta["tolerance"])
    assert msg is None, f"{name}:\n{msg}"


def test_another_seed_is_caught_at_the_reset_observation(probe):
    meta, golden = probe
    msg = ge.mismatch(golden, ge.replay(PROBE, golden, seed=ge.ENV_SEED + 1), meta["tolerance"])
    assert msg is not None and "obs:dynamics" in msg and "first at step 0, car 0" in msg, msg


def test_an_extra_step_is_caught(probe):
    """One coasting step (zero action) before the stored actions, the last one dropped:
    shapes agree, every car is a step further along from step 1 on."""
    meta, golden = probe
    acts = golden["actions"]
    shifted = dict(golden, actions=np.concatenate([np.zeros_like(acts[:1]), acts[:-1]]))
    msg = ge.mismatch(golden, ge.replay(PROBE, shifted), meta["tolerance"])
    assert msg is not None, "an extra step went unnoticed"
    for key in ("obs:dynamics", "reward", "info_distance_m"):
        assert "first at step 1, car 0" in _line(msg, key), msg


def _shift_car(car: int, dx_m: float):
    col = STATE_FIELDS.index("X_m")

    def shift(core):
        core.state.dyn[car, col] += dx_m

    return shift


def test_a_millimetre_is_caught_and_a_tenth_of_a_nanometre_is_not(probe):
    meta, golden = probe
    msg = ge.mismatch(golden, ge.replay(PROBE, golden, on_reset=_shift_car(1, 1e-3)))
    for key in ("obs:dynamics", "reward", "info_distance_m"):
        assert "first at step 1, car 1" in _line(msg, key), msg
    # last-ulp-sized differences stay far inside the tolerances
    assert ge.mismatch(golden, ge.replay(PROBE, golden, on_reset=_shift_car(1, 1e-10))) is None


def test_mismatch_names_quantity_place_and_channel(probe):
    meta, golden = probe
    tol = meta["tolerance"]
    flags = dict(golden, terminated=golden["terminated"].copy())
    flags["terminated"][5, 0] = ~flags["terminated"][5, 0]
    assert "terminated: 1 values off" in ge.mismatch(golden, flags, tol)
    rays = dict(golden, obs=golden["obs"].copy())
    rays["obs"][7, 2, 19] += 0.2 / 200  # 20 cm on the forward ray (channel 19 = ray_5)
    msg = ge.mismatch(golden, rays, tol)
    assert msg.startswith("obs:rays") and "first at step 7, car 2, ray_5" in msg, msg
    rays["obs"][7, 2, 19] = golden["obs"][7, 2, 19] + 0.05 / 200  # 5 cm: within 10 cm
    assert ge.mismatch(golden, rays, tol) is None
    laps = dict(golden, info_best_lap_s=golden["info_best_lap_s"].copy())
    laps["info_best_lap_s"][-1, 1] = 55.0  # a lap where the golden run has none (NaN)
    assert "info_best_lap_s" in ge.mismatch(golden, laps, tol)


def test_sidecars_carry_provenance_tolerances_and_a_plausible_review():
    reasons = set()
    for case in ge.CASES:
        meta, golden = ge.load(case)
        assert meta["generator"].startswith("reference/golden_env.py")
        assert meta["case"]["env_seed"] == ge.ENV_SEED and "action_seed" in meta["case"]
        assert {"python", "numpy", "jax"} <= set(meta["versions"]) and meta["git_commit"]
        assert set(meta["tolerance"]) == set(golden) - {"actions", "obs"} | set(ge.OBS_GROUPS)
        for tol in meta["tolerance"].values():
            assert {"atol", "rtol", "unit", "reason"} <= set(tol)
        review = meta["review"]
        assert review["finite"]
        assert min(review["max_episode_distance_m"]) > 10.0, "a car did not move"
        assert 5.0 < max(review["max_speed_mps"]) < 80.0
        assert golden["obs"].dtype == np.float32 and golden["actions"].dtype == np.float64
        reasons |= {e["reason"] for e in review["episode_ends"]}
    assert reasons == {"crash", "time_limit"}  # both end paths and their autoresets are held
