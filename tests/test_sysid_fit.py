"""The multiple-shooting fit: parameter mapping, recovery of a known car from its own
telemetry, refusal of a fit that does not converge, and the parameter file round trip."""

import dataclasses
import json

import numpy as np
import pytest

from pia.commands import main
from pia.dynamics.ode import OdeDynamics
from pia.dynamics.target import scenarios as sc
from pia.jax_x64 import x64
from pia.params import F3, Pacejka
from pia.sysid import fit as F
from pia.sysid import params_file as pf
from pia.sysid.telemetry import Episode

TRUE_CAR = dataclasses.replace(
    F3, drag_coeff=1.20, downforce_coeff=2.9, tire_front=Pacejka(14.368, 1.38, 1.36, 0.0, 0, 0),
    torque_map_nm=tuple(0.85 * t for t in F3.torque_map_nm),
)  # fmt: skip
"""A car the nominal F3 is wrong about: 26 % more drag, 17 % less downforce, 10 % more
front grip, 15 % less torque."""

CFG = F.FitConfig(window_steps=10, stride_steps=10, steps=60, batch_windows=16,
                  learning_rate=0.05, eval_every=20)  # fmt: skip


def synthetic_episodes(car, seed: int, n: int = 6, steps: int = 100) -> list[Episode]:
    """n cars driven 4 s by seeded smooth random commands on `car` (the ODE as 'target')."""
    rng = np.random.default_rng(seed)
    cmd = sc.smooth_random_controls(rng, n, steps)
    cmd[..., 0] *= 0.5
    r = sc.run(OdeDynamics(car), rng.uniform(20.0, 55.0, n), sc.scripted(cmd), steps)
    return [
        Episode(
            f"synthetic#{i}",
            "synthetic",
            "optimal",
            "random",
            r.states[:, i],
            r.controls[:, i],
            np.ones(steps),
        )
        for i in range(n)
    ]


def test_theta_mapping_round_trips():

    with x64():  # as inside fit(): outside, JAX would compute in float32
        _round_trips()


def _round_trips():
    theta0 = F.nominal_theta(F3)
    assert F.car_of_theta(F3, theta0) == F3  # values equal (the torque map becomes floats)
    back = np.asarray(F.theta_of_z(F.z_of_theta(theta0)))
    np.testing.assert_allclose(back, theta0, rtol=0, atol=1e-12 * (F.HI - F.LO).max())
    z = np.array([-50.0, 50.0] * 7 + [0.0])
    th = np.asarray(F.theta_of_z(z))
    span = F.HI - F.LO  # sigmoid saturates to 1.0: allow the rounding of LO + span
    assert np.all(th >= F.LO - 1e-12 * span) and np.all(th <= F.HI + 1e-12 * span)
    assert np.all(F.LO < theta0) and np.all(theta0 < F.HI), "nominal car outside the bounds"


@pytest.mark.slow  # a real fit (~15-30 s); CI time
def test_fit_recovers_a_known_car():
    train = F.make_windows(synthetic_episodes(TRUE_CAR, 0), CFG)
    val = F.make_windows(synthetic_episodes(TRUE_CAR, 1), CFG)
    res = F.fit(F3, train, val, CFG, log=lambda s: None)
    vl0, vl1 = res.history[0][2], res.history[-1][2]
    assert vl1 < 0.2 * vl0, res.history
    names = [p.name for p in F.FIT_PARAMS]
    truth = F.nominal_theta(TRUE_CAR)
    truth[names.index("torque_scale")] = 0.85
    # in 60 iterations the best-determined parameters move most of the way to the truth,
    # the front grip at least the right way (measured: drag, torque > 0.5; D_f 0.26)
    for name, lo in (("drag_coeff", 0.5), ("torque_scale", 0.5), ("tire_front.D", 0.1)):
        i = names.index(name)
        moved = (res.theta[i] - res.theta0[i]) / (truth[i] - res.theta0[i])
        assert lo < moved < 1.5, (name, res.theta0[i], res.theta[i], truth[i])
    assert np.isfinite(res.std[names.index("drag_coeff")])


@pytest.mark.slow  # a real fit (~15-30 s); CI time
def test_cli_fit_that_does_not_converge_writes_nothing(tmp_path, capsys):
    for track, seed in (("alder", 0), ("fir", 1)):
        eps = synthetic_episodes(F3, seed, n=2, steps=60)  # nominal car: nothing to gain
        np.savez(tmp_path / f"{track}-optimal.sysid.npz",
                 state=np.concatenate([e.states for e in eps]),
                 control=np.concatenate([e.controls for e in eps]),
                 grip=np.concatenate([e.grip for e in eps]),
                 episode_length=np.array([60, 60]), manoeuvre=np.array([0, 0]))  # fmt: skip
    out = tmp_path / "params.json"
    rc = main(["sysid", "fit", "--data", str(tmp_path), "--train", "alder", "--val", "fir",
               "--out", str(out), "--steps", "2", "--window-steps", "10", "--batch-windows",
               "16", "--eval-every", "1"])  # fmt: skip
    assert rc == 1
    assert "did not converge" in capsys.readouterr().out
    assert not out.exists()


def test_params_file_round_trip_and_tamper(tmp_path):
    theta = F.nominal_theta(TRUE_CAR)
    theta[[p.name for p in F.FIT_PARAMS].index("torque_scale")] = 0.85
    car = F.car_of_theta(F3, theta)
    assert car == TRUE_CAR
    P = len(F.FIT_PARAMS)
    res = F.FitResult(theta, F.nominal_theta(F3), np.full(P, 0.1), np.eye(P),
                      [(0, 2.0, 3.0), (10, 1.0, 1.5)], 100, 50, 10)  # fmt: skip
    path = tmp_path / "p.json"
    pf.write_params(path, car, res, F.FIT_PARAMS, {"data_digest": "x"})
    assert pf.load_car_params(path) == TRUE_CAR
    blob = json.loads(path.read_text())
    assert blob["loss"]["best_val"] == 1.5
    blob["car_params"]["drag_coeff"] = 0.5
    path.write_text(json.dumps(blob))
    with pytest.raises(ValueError, match="do not match car_digest"):
        pf.load_car_params(path)
    path.write_text("{}")
    with pytest.raises(ValueError, match="not a pia-sysid-params file"):
        pf.load_car_params(path)


@pytest.mark.slow
def test_fd_hessian_equals_jax_hessian():
    """hessian() (central differences of the autodiff gradient) against jax.hessian."""
    import jax
    import jax.numpy as jnp

    cfg = dataclasses.replace(CFG, window_steps=4, batch_windows=8)
    w = F.make_windows(synthetic_episodes(TRUE_CAR, 2, n=2, steps=40), cfg)
    with x64():
        obj = F.Objective(F3, cfg.batch_windows)
        theta = F.nominal_theta(F3)
        H, _ = F.hessian(obj, theta, w)
        parts = list(obj.chunks(w))
        Hj = sum(np.asarray(jax.hessian(lambda th, p=p, m=m: F.window_loss(obj.p0, th, p, m))(
            jnp.asarray(theta))) * m.sum() for p, m in parts) / w.count  # fmt: skip
    scale = np.sqrt(np.outer(np.abs(np.diag(Hj)), np.abs(np.diag(Hj)))) + 1e-30
    np.testing.assert_allclose(H / scale, Hj / scale, atol=1e-4)
