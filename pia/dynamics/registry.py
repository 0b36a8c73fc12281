"""Dynamics models by name, as the environment's `dynamics=` argument takes them."""

from __future__ import annotations

import importlib

from pia.dynamics.protocol import Dynamics

_MODELS: dict[str, str] = {
    "ode": "pia.dynamics.ode:OdeDynamics",
    "ode_simplified": "pia.dynamics.ode_simplified:SimplifiedOdeDynamics",
    "target": "pia.dynamics.target.simulator:TargetDynamics",
}


def dynamics_names() -> list[str]:
    return sorted(_MODELS)


def make_dynamics(name: str, **kwargs) -> Dynamics:
    """Build the dynamics model `name` (one of `dynamics_names()`); kwargs go to its constructor."""
    if name not in _MODELS:
        raise ValueError(f"unknown dynamics {name!r}; choose one of {dynamics_names()}")
    module_name, cls_name = _MODELS[name].split(":")
    return getattr(importlib.import_module(module_name), cls_name)(**kwargs)
