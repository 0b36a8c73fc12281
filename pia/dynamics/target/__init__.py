"""The target simulator (registry name "target"): the stand-in for Assetto Corsa.

A four-wheel vehicle model that differs from the Appendix C ODE the way a racing simulator
does (reference/target.md maps every equation to its source). Read it in this order:

- params.py: `TargetParams`, every value Tables 3-5 do not give, with its source or reason;
- tire.py: the per-wheel combined-slip, load-sensitive Magic Formula;
- powertrain.py: engine (Table 5), gearbox, limited-slip differential, wheel spin;
- model.py: the state layout, one 5 ms substep, one 40 ms control period, telemetry;
- simulator.py: `TargetDynamics`, the Dynamics protocol over it (input checks, the NumPy
  reference and the jitted JAX backend, latency, sensor noise);
- scenarios.py: closed-loop manoeuvres for any Dynamics (physics tests, goldens, sim gap).
"""

from pia.dynamics.target.model import IDX, STATE_DIM, STATE_FIELDS
from pia.dynamics.target.params import TARGET, TargetParams
from pia.dynamics.target.simulator import BACKENDS, STATE_LIMITS, TargetDynamics

__all__ = [
    "BACKENDS",
    "IDX",
    "STATE_DIM",
    "STATE_FIELDS",
    "STATE_LIMITS",
    "TARGET",
    "TargetDynamics",
    "TargetParams",
]
