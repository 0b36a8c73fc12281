"""`RacingVectorEnv`: N cars in one `RacingCore`, gymnasium's VectorEnv API with autoreset.

A thin wrapper of the pure core (pia.env.core `reset` / `step` over one `EnvParams` and
`EnvState` of N cars): autoreset is a partial `reset(params, state, cars)`. Car i behaves
exactly as a `RacingEnv` reset with seed + i (gymnasium's seeding of vector
sub-environments): both are the same core code, so the numbers are identical.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pia.dynamics.protocol import Dynamics
from pia.env.config import EnvConfig
from pia.env.core import ResetNeeded
from pia.env.racing import DEFAULT_TRACK, action_space, make_config, make_core, observation_space


class RacingVectorEnv(VectorEnv):
    """Batched `RacingEnv` (same constructor arguments, plus `num_envs` and `autoreset_mode`:
    'NextStep' (gymnasium's default: the step after an episode ends returns the reset
    observation, reward 0, and ignores that car's action) or 'SameStep' (reset at once; the
    last observation and info are in infos['final_obs'] / infos['final_info'])).

    infos: the arrays of pia.env.core.info (copies; lap_times_s is (N, 128), NaN-padded),
    with gymnasium's '_key' masks, plus `extra_info`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        track: Any = DEFAULT_TRACK,
        dynamics: str | Dynamics = "ode",
        surface: str | None = None,
        tracks_dir: str | Path | None = None,
        max_episode_steps: int | None = None,
        start: str | None = None,
        relative_actions: bool = True,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
        extra_info: Mapping[str, Any] | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        queries: str = "auto",
        **overrides: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode {autoreset_mode!r}: choose 'NextStep' or 'SameStep'"
            ) from None
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode 'Disabled' is not supported: use NextStep/SameStep")
        cfg = make_config(
            config, surface=surface, max_episode_steps=max_episode_steps, start=start, **overrides
        )
        if not relative_actions:
            cfg = make_config(cfg, actions=dataclasses.replace(cfg.actions, relative=False))
        self.core = make_core(num_envs, track, dynamics, tracks_dir, cfg, queries)
        self.num_envs = num_envs
        self.render_mode = render_mode
        if extra_info is not None and not isinstance(extra_info, Mapping):
            raise TypeError(f"extra_info must be a mapping, got {type(extra_info).__name__}")
        self.extra_info = dict(extra_info or {})
        self.metadata = {"autoreset_mode": mode, "render_modes": ["rgb_array"], "render_fps": 25}
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._pending_reset = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
            for i, s in enumerate(seeds):
                if s is not None and (isinstance(s, bool) or not isinstance(s, int) or s < 0):
                    raise ValueError(f"seed of env {i} must be an int >= 0 or None, got {s!r}")
            self.core.seed(list(seeds))
            self._np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(
                seed if isinstance(seed, int) else None
            )
        obs = self.core.reset()
        self._pending_reset[:] = False
        return obs.astype(np.float32), self._infos()

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64)
        mode = self.metadata["autoreset_mode"]
        pending = np.flatnonzero(self._pending_reset)
        if len(pending):  # NextStep: these cars ignore their action and restart
            a = a.copy()
            a[pending] = 0.0
        obs, r, term, trunc = self.core.step(a)
        if len(pending):
            obs = self.core.reset(pending)
        infos = self._infos()
        done = term | trunc
        if mode == AutoresetMode.SAME_STEP and done.any():
            final_info = {k: v.copy() for k, v in infos.items()}
            final_obs = np.where(done[:, None], obs, 0.0).astype(np.float32)
            obs = self.core.reset(np.flatnonzero(done))
            infos = self._infos()
            infos["final_obs"], infos["final_info"] = final_obs, final_info
            infos["_final_obs"] = infos["_final_info"] = done.copy()
        else:
            self._pending_reset = done
        return obs.astype(np.float32), r, term, trunc, infos

    def _infos(self) -> dict[str, np.ndarray]:
        """Copies of the info arrays of the core's last reset or step, with masks."""
        infos: dict[str, Any] = {k: np.array(v) for k, v in self.core.last_info.items()}
        for k, v in self.extra_info.items():
            infos[k] = np.full(self.num_envs, v)
        for k in list(infos):
            infos[f"_{k}"] = np.ones(self.num_envs, dtype=bool)
        return infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.core.state.tel is None:
            raise ResetNeeded("Cannot call env.render() before calling env.reset()")
        from pia.env.render import render_topdown

        return render_topdown(self.core, car=None)


def episode_infos(infos: Mapping[str, np.ndarray], done: np.ndarray) -> list[dict]:
    """Per-episode info dicts (as RacingEnv's info) of the cars with `done` (N,) True, from
    vector infos (use infos['final_info'] in SameStep mode): feeds metrics.episode_metrics."""
    out = []
    for i in np.flatnonzero(done):
        laps = infos["lap_times_s"][i]
        out.append(
            {
                "reason": str(infos["reason"][i]),
                "lap_count": int(infos["lap_count"][i]),
                "lap_times_s": [float(t) for t in laps[~np.isnan(laps)]],
                "best_lap_s": float(infos["best_lap_s"][i]),
                "distance_m": float(infos["distance_m"][i]),
                "episode_return": float(infos["episode_return"][i]),
                "episode_steps": int(infos["episode_steps"][i]),
            }
        )
    return out
