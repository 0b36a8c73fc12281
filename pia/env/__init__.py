"""The racing environment: ACGym's observation/action/reward interface on pluggable dynamics.

`RacingCore` (core.py) is the batched NumPy implementation; `RacingEnv` (racing.py) is the
core with one car and `RacingVectorEnv` (vector.py) with N. Import those modules directly.
"""
