"""pia: reference implementation of PIA-MBRL (physics-informed data augmentation for
model-based RL), with a NumPy vehicle ODE, a target simulator, tracks, a gymnasium racing
environment, a flat-file transition store and compact JAX agents."""

import gymnasium

__version__ = "0.1.0"

if "pia/Racing-v0" not in gymnasium.registry:
    gymnasium.register(
        id="pia/Racing-v0",
        entry_point="pia.env.racing:RacingEnv",
        vector_entry_point="pia.env.vector:RacingVectorEnv",
    )
