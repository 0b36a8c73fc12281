"""Golden rollouts of the racing environment (golden/env/, `cli.py golden env --regen`) on
the golden tracks (golden/track/): replay the stored actions open loop and compare
observations, rewards, terminated/truncated and infos at every step within the sidecar's
tolerances; and show that the comparison catches a car that is not the golden one."""

from __future__ import annotations

import numpy as np
import pytest

from pia import golden
from pia.golden import env as ge
from pia.golden.track import load_track_file

CASES = {c.name: c for c in ge.CASES}
PROBE = CASES["redwood_ode_random"]
"""The case the failure tests perturb: ODE, moving from step 0."""
X_M = 0
"""Column of the ODE state's X position (pia.golden.ode.STATE_COLUMNS)."""


def _line(report: str, key: str) -> str:
    """The line of a report about `key` ('' if none)."""
    return next((x for x in report.splitlines() if f".npz: {key}: " in x), "")


@pytest.fixture(scope="module")
def probe() -> tuple[dict, dict]:
    return golden.load(PROBE.path)


@pytest.mark.parametrize("name", sorted(CASES))
def test_golden_rollout(name):
    case = CASES[name]
    meta, stored = golden.load(case.path)
    assert meta["case"]["name"] == name
    assert meta["case"]["track_file"] == f"track/{case.track}.npz", "names its golden track"
    core = ge.make_env(case).core
    assert meta["case"]["params_digest"] == core.dynamics.params_digest(), "other parameters"
    assert meta["case"]["track_digest"] == ge.track_digest(load_track_file(case.track))
    report = golden.compare_file(meta, stored, ge.replay(case, stored))
    assert report is None, report


def test_another_seed_is_caught_at_the_reset_observation(probe):
    meta, stored = probe
    report = golden.compare_file(meta, stored, ge.replay(PROBE, stored, seed=ge.ENV_SEED + 1))
    assert "first at index (0, 0, " in _line(report, "obs:dynamics"), report
    assert "(step 0, car 0, channel" in _line(report, "obs:dynamics"), report


def test_an_extra_step_is_caught(probe):
    """One coasting step (zero action) before the stored actions, the last one dropped:
    shapes agree, every car is a step further along from step 1 on."""
    meta, stored = probe
    acts = stored["actions"]
    shifted = dict(stored, actions=np.concatenate([np.zeros_like(acts[:1]), acts[:-1]]))
    report = golden.compare_file(meta, stored, ge.replay(PROBE, shifted))
    assert report is not None, "an extra step went unnoticed"
    assert "(step 1, car 0, channel" in _line(report, "obs:dynamics"), report
    assert "(action 0, car 0)" in _line(report, "reward"), report
    assert "(step 1, car 0)" in _line(report, "info_distance_m"), report


def _shift_car(car: int, dx_m: float):
    def shift(core):
        core.state.dyn[car, X_M] += dx_m

    return shift


def test_a_millimetre_is_caught_and_a_tenth_of_a_nanometre_is_not(probe):
    meta, stored = probe
    report = golden.compare_file(
        meta, stored, ge.replay(PROBE, stored, on_reset=_shift_car(1, 1e-3))
    )
    assert "(step 1, car 1, channel" in _line(report, "obs:dynamics"), report
    assert "(action 0, car 1)" in _line(report, "reward"), report
    assert "(step 1, car 1)" in _line(report, "info_distance_m"), report
    # last-ulp-sized differences stay far inside the tolerances
    tiny = ge.replay(PROBE, stored, on_reset=_shift_car(1, 1e-10))
    assert golden.compare_file(meta, stored, tiny) is None


def test_mismatch_names_quantity_place_and_channel(probe):
    meta, stored = probe
    flags = dict(stored, terminated=stored["terminated"].copy())
    flags["terminated"][5, 0] = ~flags["terminated"][5, 0]
    assert "terminated: 1 of 450 values out of tolerance (must be equal, bool)" in (
        golden.compare_file(meta, stored, flags)
    )
    rays = dict(stored, obs=stored["obs"].copy())
    rays["obs"][7, 2, 19] += 0.2 / 200  # 20 cm on the forward ray (channel 19 = ray_5)
    report = golden.compare_file(meta, stored, rays)
    assert report.startswith("golden/env/redwood_ode_random.npz: obs:rays: 1 of"), report
    assert "first at index (7, 2, 19) (step 7, car 2, channel 19 (ray_5))" in report, report
    assert "(|diff| <= 0.0005 + 0 |golden| observation units (m / 200)" in report, report
    rays["obs"][7, 2, 19] = stored["obs"][7, 2, 19] + 0.05 / 200  # 5 cm: within 10 cm
    assert golden.compare_file(meta, stored, rays) is None
    laps = dict(stored, info_best_lap_s=stored["info_best_lap_s"].copy())
    laps["info_best_lap_s"][-1, 1] = 55.0  # a lap where the golden run has none (NaN)
    assert "info_best_lap_s: 1 of" in golden.compare_file(meta, stored, laps)


def test_sidecars_carry_the_case_and_a_plausible_review():
    reasons = set()
    for case in ge.CASES:
        meta, stored = golden.load(case.path)
        assert meta["case"]["env_seed"] == ge.ENV_SEED and "action_seed" in meta["case"]
        # the random cases also store their starts (tests/test_golden_env_starts.py)
        assert meta["inputs"] == ["actions", *(ge.START_ARRAYS if case.start == "random" else ())]
        review = meta["case"]["review"]
        assert review["finite"]
        assert min(review["max_episode_distance_m"]) > 10.0, "a car did not move"
        assert 5.0 < max(review["max_speed_mps"]) < 80.0
        assert stored["obs"].dtype == np.float32 and stored["actions"].dtype == np.float64
        reasons |= {e["reason"] for e in review["episode_ends"]}
    assert reasons == {"crash", "time_limit"}  # both end paths and their autoresets are held
