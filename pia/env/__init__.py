"""The racing environment: ACGym's observation/action/reward interface on pluggable dynamics.

core.py is the batched NumPy implementation as pure functions, `reset(params, key)` and
`step(params, state, action)` over frozen `EnvParams` and an `EnvState` NamedTuple;
`RacingCore` there is the mutable wrapper holding (params, state), `RacingEnv` (racing.py)
the gymnasium env with one car and `RacingVectorEnv` (vector.py) with N. Import those
modules directly.
"""
