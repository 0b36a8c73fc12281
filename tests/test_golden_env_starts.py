"""The starts of the env goldens' `random` cases, stored as inputs (golden/env/*_random.npz,
`start_*`): they are what the env draws, a port can place its cars from them, and a changed
one is caught with the file, array and index named."""

from __future__ import annotations

import numpy as np
import pytest

from pia import golden
from pia.env.observation import LAYOUT
from pia.golden import env as ge

RANDOM = [c for c in ge.CASES if c.start == "random"]
EXACT = {k: golden.tolerance(0, 0, "-", "stored draws") for k in ge.START_ARRAYS}
# the draws (rows, cars, uniforms) are exact; the float64 geometry placed from them (s, xy,
# heading, speed) may differ in the last bits between CPUs: numpy's SIMD arctan2 gave a
# heading 4.4e-16 rad apart on AMD EPYC and on Intel Xeon (the writer), 2026-12-22
EXACT.update(
    {
        k: golden.tolerance(1e-9, 0, "m, rad, m/s", "float64 geometry of the draws")
        for k in ("start_raceline_s_m", "start_xy_m", "start_yaw_rad", "start_speed_mps")
    }
)
# fmt: skip
PROBE = next(c for c in RANDOM if c.name == "redwood_ode_random")


@pytest.mark.parametrize("case", RANDOM, ids=lambda c: c.name)
def test_stored_starts_are_the_draws_of_the_env(case):
    meta, stored = golden.load(case.path)
    assert meta["inputs"] == ["actions", *ge.START_ARRAYS]
    assert "starts" in meta["case"]
    report = golden.compare(
        stored, ge.start_draws(case, stored), EXACT, f"golden/{meta['file']}", meta["arrays"]
    )
    assert report is None, report
    rows, cars = stored["start_row"], stored["start_car"]
    # one start per car at row 0, then one per episode end (the NextStep autoreset row)
    assert (rows[: ge.NUM_CARS] == 0).all() and list(cars[: ge.NUM_CARS]) == [0, 1, 2]
    ends = stored["terminated"] | stored["truncated"]
    assert len(rows) == ge.NUM_CARS + int(ends[:-1].sum()), "a reset per episode end"
    assert ((stored["start_u"] >= 0) & (stored["start_u"] < 1)).all()
    # the reset observation shows the stored speed (channel 0: speed / 80 m/s, float32)
    speed = stored["obs"][rows, cars, 0].astype(np.float64) * LAYOUT[0].scale
    np.testing.assert_allclose(speed, stored["start_speed_mps"], rtol=1e-6, atol=1e-5)
    lo, hi = meta["case"]["env_config"]["random_start_speed_frac"]
    assert (stored["start_speed_mps"] > 0).all() and lo < hi


def test_line_cases_store_no_starts():
    for case in ge.CASES:
        if case.start == "line":
            meta, stored = golden.load(case.path)
            assert meta["inputs"] == ["actions"] and not any(k.startswith("start_") for k in stored)


def test_the_replay_draws_exactly_the_stored_starts():
    """After replaying the stored actions each car's generator has drawn 2 uniforms per
    stored start and no more, and they are the stored ones."""
    meta, stored = golden.load(PROBE.path)
    cores = []
    ge.replay(PROBE, stored, on_reset=cores.append)
    for car in range(ge.NUM_CARS):
        mine = stored["start_u"][stored["start_car"] == car]
        gen = np.random.default_rng(ge.ENV_SEED + car)
        np.testing.assert_array_equal(gen.random(2 * len(mine)).reshape(-1, 2), mine)
        assert cores[0].rngs[car].bit_generator.state == gen.bit_generator.state, car


def test_a_changed_start_is_named():
    meta, stored = golden.load(PROBE.path)
    moved = dict(stored, start_u=stored["start_u"].copy())
    moved["start_u"][3, 1] += 1e-3
    report = golden.compare(stored, moved, EXACT, f"golden/{meta['file']}", meta["arrays"])
    assert report.startswith("golden/env/redwood_ode_random.npz: start_u: 1 of"), report
    assert "first at index (3, 1) (reset 3, draw 1 (speed_fraction))" in report, report
    # and the draws of another seed are not the stored ones
    other = ge.start_draws(PROBE, stored, seed=ge.ENV_SEED + 1)
    report = golden.compare(stored, other, EXACT, f"golden/{meta['file']}", meta["arrays"])
    assert "start_u: " in report and "start_speed_mps: " in report, report
