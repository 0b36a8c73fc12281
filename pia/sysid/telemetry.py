"""Telemetry for system identification: target-simulator runs, stored and checked.

`collect_track` drives a batch of cars on one track with the target simulator ("target",
standing in for Assetto Corsa): the reference driver, and the reference driver with
excitation manoeuvres laid over its commands (steering steps with lifts, steering sweeps,
braking pulses in turns), on the optimal surface and on the low-grip 'dusty' one.

Storage (reference/sysid.md, "Telemetry"): per track and surface, one pia.store dataset
`OUT/<track>-<surface>/` holds what the env records (obs, action, reward). The store has no
slot for extra per-step fields and keeps float32, so the state needed to replay the ODE goes
in a sidecar `OUT/<track>-<surface>.sysid.npz` (float64, allow_pickle=False):

| array | shape | unit |
|---|---|---|
| state | (sum(T_e + 1), 6) | [X_m, Y_m, psi_rad, vx_mps, vy_mps, r_radps] at every obs |
| control | (sum(T_e), 4) | [delta_cmd_rad, throttle 0..1, brake 0..1, gear] applied |
| grip | (sum(T_e),) | surface grip multiplier of each step |
| episode_length | (E,) int64 | T_e; episode e matches store episode e |
| manoeuvre | (E,) int64 | index into MANOEUVRES |

The dataset manifest's `extra["sysid"]` names the sidecar and its SHA-256, so a loader
detects a sidecar that does not belong to its dataset.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MANOEUVRES = ("driver", "steps", "sweep", "brake_turn")
"""Excitation laid over the reference driver's commands (index stored per episode)."""

SURFACE_MANOEUVRES = {"optimal": MANOEUVRES, "dusty": ("driver", "sweep")}
"""Which manoeuvres run on which surface (dusty = grip 0.86: the low-grip runs)."""

SIDECAR_SUFFIX = ".sysid.npz"


@dataclass(frozen=True)
class Episode:
    """One recorded episode: states (T + 1, 6), controls (T, 4), grip (T,); float64."""

    source: str  # sidecar file and episode index, for error messages
    track: str
    surface: str
    manoeuvre: str
    states: np.ndarray
    controls: np.ndarray
    grip: np.ndarray


def excitation(kind: str, t_s: np.ndarray, phase_s: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Offsets on the driver's absolute command (N, 3) [steer_deg, pedal, brake] (pedal and
    brake in [-1, 1] command units; NaN = keep the driver's) at times t_s (N,), s.

    steps: every 2.5 s a 0.5 s steering step of +-25 deg at the wheel (sign alternating),
    every second one with the throttle lifted. sweep: a +-20 deg steering chirp, 0.3 -> 2.5 Hz
    over 10 s, repeated. brake_turn: every 3 s, 0.6 s at 70 % brake, throttle off, while the
    driver keeps steering (braking in turns).
    """
    n = t_s.shape[0]
    out = np.full((n, 3), np.nan)
    out[:, 0] = 0.0
    t = t_s + phase_s
    if kind == "steps":
        k = np.floor(t / 2.5)
        on = (t - 2.5 * k) < 0.5
        out[:, 0] = np.where(on, 25.0 * sign * np.where(k % 2 == 0, 1.0, -1.0), 0.0)
        out[:, 1] = np.where(on & (k % 4 < 2), -1.0, np.nan)
    elif kind == "sweep":
        tau = np.mod(t, 10.0)
        f0, f1 = 0.3, 2.5
        phase = 2 * np.pi * (f0 * tau + 0.5 * (f1 - f0) / 10.0 * tau**2)
        out[:, 0] = 20.0 * sign * np.sin(phase)
    elif kind == "brake_turn":
        on = np.mod(t, 3.0) < 0.6
        out[:, 1] = np.where(on, -1.0, np.nan)
        out[:, 2] = np.where(on, 2.0 * 0.7 - 1.0, np.nan)
    elif kind != "driver":
        raise ValueError(f"unknown manoeuvre {kind!r}; choose one of {MANOEUVRES}")
    return out


def collect_track(
    track: str, surface: str, out_dir: Path, cars_per_manoeuvre: int, seconds: float, seed: int
) -> Path:
    """Drive the manoeuvres of `surface` on `track` with the target simulator; write the
    store dataset and its sidecar under out_dir; returns the sidecar path."""
    import pia
    from pia.env import actions as act
    from pia.env.driver import DriverConfig, ReferenceDriver
    from pia.env.observation import LAYOUT_NAME, OBS_DIM
    from pia.env.racing import make_core
    from pia.store import DatasetMeta, DatasetWriter

    kinds = SURFACE_MANOEUVRES[surface]
    man = np.repeat(np.arange(len(kinds)), cars_per_manoeuvre)  # (N,) into kinds
    n = man.size
    steps = int(round(seconds / 0.04))
    core = make_core(n, track, "target", None, start="random", surface=surface,
                     max_episode_steps=steps)  # fmt: skip
    core.seed([seed * 1000 + i for i in range(n)])
    rng = np.random.default_rng(seed)
    phase, sign = rng.uniform(0.0, 10.0, n), rng.choice([-1.0, 1.0], n)
    grip0 = core.grip()[0]
    driver = ReferenceDriver(core.track, DriverConfig(mu=1.05 * grip0, grip=grip0))
    obs = [core.reset().astype(np.float32).copy()]
    tel = core.state.tel
    states = [_state_of(tel)]
    controls, grips, actions, rewards, ended = [], [], [], [], np.full(n, -1)
    for t in range(steps):
        st = core.state
        target = driver.controls(core)  # (N, 3) absolute [steer_deg, pedal, brake]
        for k, kind in enumerate(kinds):
            rows = man == k
            off = excitation(kind, np.full(rows.sum(), t * 0.04), phase[rows], sign[rows])
            target[rows, 0] += off[:, 0]
            for j in (1, 2):
                target[rows, j] = np.where(np.isnan(off[:, j]), target[rows, j], off[:, j])
        a = act.to_action(target, st.held, core.cfg.actions)
        gear = st.gear.copy()
        live = st.reason == 0
        _, r, term, trunc = core.step(np.where(live[:, None], a, 0.0))
        controls.append(act.to_control(core.state.held, gear))  # as the core applied it
        grips.append(core.grip())
        actions.append(act.validate(a, n).astype(np.float32))
        rewards.append(r)
        obs.append(core.state.obs.astype(np.float32).copy())
        states.append(_state_of(core.state.tel))
        ended[(ended < 0) & (term | trunc)] = t + 1
        if (ended > 0).all():
            break
    ended[ended < 0] = len(controls)
    meta_extra = {"manoeuvres": list(kinds), "seconds": seconds, "seed": seed}
    sidecar = out_dir / f"{core.track.name}-{surface}{SIDECAR_SUFFIX}"
    arrays = _pack(np.stack(states), np.stack(controls), np.stack(grips), ended, man)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(sidecar, **arrays)
    digest = file_sha256(sidecar)
    meta = DatasetMeta(
        obs_layout=LAYOUT_NAME, obs_dim=OBS_DIM, act_dim=3,
        action_semantics=act.ACTION_SEMANTICS, track_id=core.track.name, source_id="target",
        surface=surface, dynamics=core.dynamics.name,
        dynamics_digest=core.dynamics.params_digest(), policy="reference-driver+excitation",
        seed=seed, code_version=pia.__version__,
        extra={"sysid": {"sidecar": sidecar.name, "sha256": digest, **meta_extra}},
    )  # fmt: skip
    obs_a, act_a, rew_a = np.stack(obs), np.stack(actions), np.stack(rewards)
    with DatasetWriter(out_dir / f"{core.track.name}-{surface}", meta) as w:
        for i in range(n):
            T = int(ended[i])
            w.add_episode(obs_a[: T + 1, i], act_a[:T, i], rew_a[:T, i],
                          terminated=bool(core.state.reason[i] in (1, 2)),
                          truncated=bool(core.state.reason[i] == 3))  # fmt: skip
    return sidecar


def _state_of(tel) -> np.ndarray:
    return np.stack(
        [tel.x_m, tel.y_m, tel.yaw_rad, tel.vx_mps, tel.vy_mps, tel.yaw_rate_radps], axis=-1
    ).astype(np.float64)


def _pack(states, controls, grips, ended, man) -> dict[str, np.ndarray]:
    """Concatenate per-car runs (T+1, N, 6), (T, N, 4), (T, N) cut at `ended` (N,)."""
    n = ended.size
    return {
        "state": np.concatenate([states[: ended[i] + 1, i] for i in range(n)]),
        "control": np.concatenate([controls[: ended[i], i] for i in range(n)]),
        "grip": np.concatenate([grips[: ended[i], i] for i in range(n)]),
        "episode_length": ended.astype(np.int64),
        "manoeuvre": man.astype(np.int64),
    }


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# --- loading and checking ----------------------------------------------------------------------


def load_sidecar(path: Path, min_steps: int) -> list[Episode]:
    """Episodes of one sidecar, checked: arrays present with the documented shapes, finite,
    no stuck channel, each episode at least min_steps long, and (when its dataset sits beside
    it) the SHA-256 recorded in the dataset's manifest. ValueError naming the file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: telemetry sidecar not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in ("state", "control", "grip", "episode_length", "manoeuvre")}
    except KeyError as err:
        raise ValueError(f"{path}: missing array {err}") from None
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: not a readable .npz ({err})") from None
    track, surface, kinds = _describe(path)
    lengths = a["episode_length"]
    if a["state"].shape != (int(lengths.sum()) + lengths.size, 6) or a["control"].shape != (
        int(lengths.sum()),
        4,
    ):
        raise ValueError(
            f"{path}: state {a['state'].shape} / control {a['control'].shape} do not match "
            f"episode_length (sum {int(lengths.sum())}, {lengths.size} episodes)"
        )
    episodes, s0, c0 = [], 0, 0
    for e, T in enumerate(lengths.tolist()):
        x, u, g = a["state"][s0 : s0 + T + 1], a["control"][c0 : c0 + T], a["grip"][c0 : c0 + T]
        s0, c0 = s0 + T + 1, c0 + T
        where = f"{path}: episode {e}"
        check_episode(where, x, u, g, min_steps)
        kind = kinds[int(a["manoeuvre"][e])] if kinds else str(int(a["manoeuvre"][e]))
        episodes.append(Episode(f"{path.name}#{e}", track, surface, kind, x, u, g))
    return episodes


STATE_NAMES = ("X_m", "Y_m", "psi_rad", "vx_mps", "vy_mps", "r_radps")
CONTROL_NAMES = ("delta_cmd_rad", "throttle", "brake", "gear")


def check_episode(where: str, x: np.ndarray, u: np.ndarray, g: np.ndarray, min_steps: int) -> None:
    """Refuse telemetry a fit cannot use: NaN/inf, a stuck channel (a state channel that
    never changes over > 2 s: a dead sensor), or fewer than min_steps steps."""
    if u.shape[0] < min_steps:
        raise ValueError(f"{where}: {u.shape[0]} steps, fewer than the {min_steps} a window needs")
    for arr, names in ((x, STATE_NAMES), (u, CONTROL_NAMES), (g[:, None], ("grip",))):
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = (int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{where}: {names[col]} is NaN/inf at step {row}")
    if x.shape[0] > 50:
        for i in (0, 1, 3, 5):  # position, speed and yaw rate always move in a driven car
            if np.ptp(x[:, i]) == 0.0:
                raise ValueError(f"{where}: channel {STATE_NAMES[i]} is stuck at {x[0, i]}")


def _describe(path: Path) -> tuple[str, str, tuple[str, ...]]:
    """(track, surface, manoeuvre names) from the dataset beside the sidecar, else the name."""
    stem = path.name[: -len(SIDECAR_SUFFIX)] if path.name.endswith(SIDECAR_SUFFIX) else path.stem
    track, _, surface = stem.rpartition("-")
    manifest = path.parent / stem / "manifest.json"
    if not manifest.is_file():
        return track or stem, surface, ()
    from pia.store.schema import read_manifest

    sysid = read_manifest(manifest.parent)[0].extra.get("sysid", {})
    if sysid.get("sha256") and sysid["sha256"] != file_sha256(path):
        raise ValueError(f"{path}: SHA-256 differs from the one recorded in {manifest}")
    return track, surface, tuple(sysid.get("manoeuvres", ()))


def find_sidecars(data_dir: Path, tracks: tuple[str, ...]) -> list[Path]:
    """The sidecars of `tracks` (both surfaces) under data_dir; FileNotFoundError if a
    track has none."""
    out = []
    for t in tracks:
        found = sorted(Path(data_dir).glob(f"{t}-*{SIDECAR_SUFFIX}"))
        if not found:
            raise FileNotFoundError(f"{data_dir}: no telemetry for track {t!r} (run sysid collect)")
        out.extend(found)
    return out


TRAIN_TRACKS = ("alder", "birch", "cedar", "dogwood", "elm")
"""Built-in training tracks (pia.track.catalog 15T) whose telemetry the fit uses."""
VAL_TRACKS = ("fir", "ginkgo")
"""Other training tracks: validation set of the fit (best iterate, convergence check)."""
TEST_TRACKS = ("oval", "redwood", "sequoia")
"""The built-in test split: never seen by the fit; the report's held-out numbers."""


def collect(
    tracks: tuple[str, ...], out_dir: Path, seconds: float, cars: int, seed: int, log=print
) -> list[Path]:
    """collect_track for each track and surface. The seed of a run is derived from `seed`,
    the track's position in the built-in catalog and the surface, so a subset reproduces
    the same runs as the full set."""
    from pia.track.catalog import builtin_track_names

    names = builtin_track_names()
    out = []
    for track in tracks:
        base = seed * 100 + (names.index(track) if track in names else len(names))
        for j, surface in enumerate(SURFACE_MANOEUVRES):
            path = collect_track(track, surface, Path(out_dir), cars, seconds, base * 2 + j)
            eps = load_sidecar(path, 1)
            steps = sum(e.controls.shape[0] for e in eps)
            log(f"sysid collect: {path.name}: {len(eps)} episodes, {steps} steps")
            out.append(path)
    return out
