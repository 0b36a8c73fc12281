"""Fast layer: one env step's dynamics, telemetry and track queries in one jitted call.

The env core's step (pia/env/core.py) calls the dynamics' `step`, then its `telemetry` at
the new state, then the track's queries at the car's new pose: for one car on the NumPy
ODE that is three layers of small-array calls. For a dynamics that offers its model in JAX
(`jax_model()`: the Appendix C ODE, pia/dynamics/ode_jax.py) and a pia.track.Track, this
runs all three as one XLA program per step (float64): ode_jax's period, its telemetry at
the new state, and pia.track.fused's queries. Each piece is tested equal to its spec
(tests/test_ode_jax.py, tests/test_track_fused.py); the env on it is tested against the
env on the spec (tests/test_env_fused_step.py). Up to FUSED_MAX_CARS cars.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from pia.dynamics import ode_jax
from pia.dynamics.protocol import Telemetry
from pia.jax_x64 import x64
from pia.track.fused import FusedQueries, StepQueries, pad_cars, step_queries

_TEL = {name: k for k, name in enumerate(ode_jax.TELEMETRY_FIELDS)}
_SLIP = [_TEL[f"slip_{w}_deg"] for w in ("fl", "fr", "rl", "rr")]


@jax.jit
def _fused_step(p, tables, x, u, grip, s_hint, wheel_body):
    """(N, 6 + 16 + queries): the state after one period, its telemetry, its queries."""
    x1 = ode_jax._step(p, x, u, grip)
    tel = ode_jax.telemetry_t(p, x1, u, grip)
    cars = jnp.stack([tel[:, _TEL["x_m"]], tel[:, _TEL["y_m"]], tel[:, _TEL["yaw_rad"]], s_hint])
    return jnp.concatenate([x1, tel, step_queries(tables, cars, wheel_body)], axis=1)


class FusedStep:
    """Dynamics period + telemetry + track queries of up to FUSED_MAX_CARS cars, one call."""

    def __init__(self, dynamics, queries: FusedQueries):
        self.queries = queries
        with x64():
            self.params = jax.tree.map(jnp.asarray, dynamics.jax_model())

    @staticmethod
    def supports(dynamics) -> bool:
        """Whether `dynamics` offers its model in JAX (`jax_model()`, ode_jax's params)."""
        return callable(getattr(dynamics, "jax_model", None))

    def __call__(self, x, u, grip, s_hint_m, wheel_body_m):
        """(state after the period (N, 6), Telemetry there, StepQueries there) of cars at
        states x (N, 6) under controls u (N, 4) on grips (N,), searched from s_hint_m (N,)."""
        n = x.shape[0]
        args = [pad_cars(np.asarray(a, np.float64)) for a in (x, u, grip, s_hint_m)]
        with x64():
            out = _fused_step(self.params, self.queries.tables, *args,
                              np.asarray(wheel_body_m, np.float64))  # fmt: skip
            out = np.asarray(out)[:n]
        tel = out[:, 6 : 6 + len(_TEL)]
        telemetry = Telemetry(
            **{k: tel[:, i].copy() for k, i in _TEL.items() if not k.startswith("slip_")},
            slip_angle_deg=tel[:, _SLIP],
        )
        return out[:, :6], telemetry, self.queries.unpack(out[:, 6 + len(_TEL) :])


__all__ = ["FusedStep", "StepQueries"]
