"""The reference driver laps tracks with the ODE, batched and with exploration noise."""

from __future__ import annotations

import numpy as np
import pytest

from pia.dynamics.registry import make_dynamics
from pia.env.config import EnvConfig
from pia.env.core import RacingCore
from pia.env.driver import DriverConfig, ReferenceDriver, drive
from pia.env.speed_profile import cornering_speed
from pia.params import F3
from pia.track import builtin_track_names, circle_track, load_track


def test_driver_laps_a_circle_within_physical_bounds():
    track = circle_track(60.0, 12.0)
    core = RacingCore(track, make_dynamics("ode"), 1, EnvConfig())
    driver = ReferenceDriver(track)
    info = drive(core, driver.act, 3000, max_laps=2)[0]
    assert info["reason"] == "" and info["lap_count"] == 2
    r_line = float(np.mean(np.hypot(*np.asarray(track.raceline.xy).T)))
    # the flying lap is no faster than the best tyre (rear D = 1.69) could corner, and
    # within 25 % of a conservative mu = 1.0 point mass with downforce (Appendix C.3)
    v_fast = cornering_speed(np.array([1 / r_line]), F3.tire_rear.D, 200.0)[0]
    v_slow = cornering_speed(np.array([1 / r_line]), 1.0, 200.0)[0]
    lap_s = info["lap_times_s"][1]
    assert 2 * np.pi * r_line / v_fast < lap_s < 1.25 * 2 * np.pi * r_line / v_slow
    assert info["lap_times_s"][0] > lap_s  # standing start


def test_driver_is_batched_and_noise_is_seeded():
    track = circle_track(80.0, 12.0)
    core = RacingCore(track, make_dynamics("ode"), 3, EnvConfig())
    driver = ReferenceDriver(track)
    core.reset()
    for _ in range(50):
        core.step(driver.act(core))
    s = core.state
    np.testing.assert_array_equal(s.obs[0], s.obs[1])  # same start, same driver: identical
    a1 = driver.act_noisy(core, np.random.default_rng(5), 0.2)
    a2 = driver.act_noisy(core, np.random.default_rng(5), 0.2)
    np.testing.assert_array_equal(a1, a2)
    assert np.all(np.abs(a1) <= 1.0) and not np.array_equal(a1, driver.act(core))
    rng = np.random.default_rng(0)
    infos = drive(core, lambda c: driver.act_noisy(c, rng, 0.1), 200)
    assert all(np.isfinite(i["distance_m"]) for i in infos)


def test_lower_mu_drives_slower():
    track = circle_track(80.0, 12.0)
    fast = ReferenceDriver(track).v_ref_mps.mean()
    slow = ReferenceDriver(track, DriverConfig(mu=0.8)).v_ref_mps.mean()
    assert slow < fast


@pytest.mark.slow
@pytest.mark.parametrize("name", builtin_track_names())
def test_driver_laps_every_builtin_track(name):
    track = load_track(name)
    core = RacingCore(track, make_dynamics("ode"), 1, EnvConfig())
    info = drive(core, ReferenceDriver(track).act, 15000, max_laps=1)[0]
    assert info["lap_count"] == 1, f"{name}: {info['reason']} at {info['progress_m']:.0f} m"


@pytest.mark.slow
@pytest.mark.parametrize("code", ["IND", "RBR", "SIL", "BRN", "MNZ"])
def test_driver_laps_real_circuits(code, real_tracks_dir):
    track = load_track(code, tracks_dir=real_tracks_dir)
    core = RacingCore(track, make_dynamics("ode"), 1, EnvConfig())
    info = drive(core, ReferenceDriver(track).act, 15000, max_laps=1)[0]
    assert info["lap_count"] == 1, f"{code}: {info['reason']} at {info['progress_m']:.0f} m"


def test_cli_drive_smoke(capsys):
    """`cli.py drive` (its sub-command alone: importing every command is slow)."""
    import argparse

    from pia.commands import drive as drive_cmd

    parser = argparse.ArgumentParser()
    drive_cmd.register(parser.add_subparsers())

    def main(argv):
        args = parser.parse_args(argv)
        return args.func(args)

    rc = main(["drive", "--track", "hazel", "--max-steps", "30", "--laps", "1"])
    out = capsys.readouterr().out
    assert rc == 1 and "track hazel" in out and "no lap completed" in out
    rc = main(["drive", "--track", "hazel", "--max-steps", "5", "--json"])
    assert rc == 1 and '"reason": "time_limit"' in capsys.readouterr().out


def _first_steps(floor_m: float, steps: int):
    """(held steering-wheel angle per step (steps,), final info) of the driver from the
    oval's grid slot at rest (6.2 m left of the racing line) on the ODE."""
    track = load_track("oval")
    core = RacingCore(track, make_dynamics("ode"), 1, EnvConfig(start="line"))
    driver = ReferenceDriver(track, DriverConfig(lookahead_floor_m=floor_m))
    core.reset()
    held = []
    for _ in range(steps):
        core.step(driver.act(core))
        held.append(core.state.held[0, 0])
    return np.array(held), core.info(0)


def test_lookahead_floor_merges_from_the_grid_slot_instead_of_locking():
    lock = EnvConfig().actions.steer_lock_deg
    held, _ = _first_steps(0.0, 60)
    # the default driver asks for full lock before the car has moved a metre
    assert np.abs(held[:12]).max() == pytest.approx(lock)
    held, info = _first_steps(15.0, 300)
    # with a 15 m floor it merges: well under half lock, and it is still on track
    assert np.abs(held).max() < 0.5 * lock
    assert info["reason"] == "" and info["distance_m"] > 100.0


def test_lookahead_floor_leaves_driving_above_its_speed_unchanged():
    track = circle_track(80.0, 12.0)
    core = RacingCore(track, make_dynamics("ode"), 2, EnvConfig())
    base, floored = (
        ReferenceDriver(track),
        ReferenceDriver(track, DriverConfig(lookahead_floor_m=15.0)),
    )
    core.reset()
    for _ in range(300):
        core.step(base.act(core))
    assert core.state.tel.speed_mps.min() > 20.0  # above (15 - 6) / 0.45 m/s
    np.testing.assert_array_equal(base.controls(core), floored.controls(core))
    # below it the floor lengthens the look-ahead: from the oval's grid slot at rest it
    # asks for less steering towards the racing line
    oval = load_track("oval")
    core = RacingCore(oval, make_dynamics("ode"), 1, EnvConfig(start="line"))
    core.reset()
    steer = [ReferenceDriver(oval, DriverConfig(lookahead_floor_m=f)).controls(core)[0, 0]
             for f in (0.0, 15.0)]  # fmt: skip
    assert abs(steer[1]) < 0.5 * abs(steer[0])


def test_buffer_flag_sets_the_data_drivers_floor():
    from pia.pipeline.buffer import _driver_policy
    from pia.pipeline.config import BufferConfig

    oval = load_track("oval")
    core = RacingCore(oval, make_dynamics("ode"), 1, EnvConfig(start="line"))
    core.reset()
    quiet = dict(driver_noise=0.0, random_action_prob=0.0, burst_prob=0.0)
    floored = _driver_policy(core, BufferConfig(driver_lookahead_floor_m=15.0, **quiet))
    plain = _driver_policy(core, BufferConfig(**quiet))
    rng, driver = (
        np.random.default_rng(0),
        ReferenceDriver(oval, DriverConfig(lookahead_floor_m=15.0)),
    )
    for _ in range(5):  # at rest both first ask for the full steering rate; then they part
        core.step(driver.act(core))
    expect = driver.act(core)
    np.testing.assert_array_equal(floored(core.state.obs, rng), expect)
    assert not np.array_equal(plain(core.state.obs, rng), expect)
