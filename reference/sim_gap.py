"""Regenerate the sim-to-sim gap tables (reference/sim_gap.md) and reference/figures/handling.png.

The gap between the Appendix C ODE ("ode") and the target simulator ("target"), measured
three ways (issue 5):

1. Open loop: the same seeded command sequences (steering, throttle, brake; each model's own
   automatic gearbox) from the same state; position and speed divergence after 1, 5, 25 s.
2. Closed loop: the reference driver (pia.env.driver) on >= 5 tracks, one flying lap per
   car; lap times ODE vs target at the default aggressiveness, and the most aggressive
   setting that still finishes on the ODE ("tuned on the ODE at the limit") run on the target.
3. Steady-state handling: lateral g versus steering-wheel angle at 60, 120, 200 km/h.

    python reference/sim_gap.py [--tracks-dir TUMFTM_DIR] [--jobs 2] [--quick]
                                [--laps-cache FILE]

--quick runs a reduced version (2 tracks, fewer sequences) for a smoke check, and prints it
without writing. Everything is seeded; the lap table depends on the env and the driver.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import math
import multiprocessing
import os
import platform
import time
from pathlib import Path

import numpy as np

from pia.dynamics.ode import OdeDynamics
from pia.dynamics.protocol import CONTROL_DT_S
from pia.dynamics.target import TargetDynamics
from pia.dynamics.target import scenarios as sc

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "reference" / "sim_gap.md"
FIGURE = ROOT / "reference" / "figures" / "handling.png"
SEED = 5
HORIZONS_S = (1.0, 5.0, 25.0)
SPEEDS_KMH = (60.0, 120.0, 200.0)
STEER_RAD = np.linspace(0.05, 3.0, 40)
"""Steering-wheel angles of the handling sweep, rad (road wheel = / 13.5, Table 3)."""
BUILTIN_TRACKS = ("oval", "alder", "birch", "cedar", "dogwood")
REAL_TRACKS = ("MNZ", "SIL", "RBR")
"""Paper codes run when a TUMFTM database is given (Monza, Silverstone, Red Bull Ring)."""
MU_GRID = (1.00, 1.10, 1.15, 1.20, 1.25, 1.30, 1.35, 1.40, 1.50, 1.60, 1.80, 2.00)
"""Reference-driver aggressiveness (DriverConfig.mu, the friction its speed profile assumes);
1.15 is the default."""
MU_DEFAULT = 1.15


def models() -> dict:
    return {"ode": OdeDynamics(), "target": TargetDynamics()}


# --- 1. open loop -----------------------------------------------------------------------------


def gentle_commands(rng: np.random.Generator, n: int, steps: int) -> np.ndarray:
    """(steps, n, 3) moderate commands: the aggressive sequence with steering scaled to a
    third and brake halved, so most cars stay below the grip limit."""
    cmd = sc.smooth_random_controls(rng, n, steps)
    cmd[..., 0] *= 1.0 / 3.0
    cmd[..., 2] *= 0.5
    return cmd


def open_loop(n: int) -> list[dict]:
    """Rows of the open-loop table: per command family and horizon, divergence statistics."""
    steps = int(round(max(HORIZONS_S) / CONTROL_DT_S))
    rows = []
    for family, make in (("gentle", gentle_commands), ("aggressive", sc.smooth_random_controls)):
        rng = np.random.default_rng(SEED)
        speed0 = rng.uniform(10.0, 60.0, n)
        cmd = make(rng, n, steps)
        runs = {name: sc.run(m, speed0, sc.scripted(cmd), steps) for name, m in models().items()}
        xy = {
            "ode": runs["ode"].states[:, :, :2],
            "target": runs["target"].states[:, :, :2],
        }
        for h in HORIZONS_S:
            t = int(round(h / CONTROL_DT_S))
            dpos = np.linalg.norm(xy["ode"][t] - xy["target"][t], axis=1)
            dv = np.abs(runs["ode"].speed_mps[t] - runs["target"].speed_mps[t])
            rows.append({
                "family": family, "horizon_s": h, "n": n,
                "dpos_median_m": float(np.median(dpos)),
                "dpos_p90_m": float(np.quantile(dpos, 0.9)),
                "dv_median_mps": float(np.median(dv)), "dv_p90_mps": float(np.quantile(dv, 0.9)),
            })  # fmt: skip
    return rows


# --- 3. steady-state handling -----------------------------------------------------------------


def handling() -> dict:
    """{model: {v_kmh: (steer (K,), ay_g (K,), held (K,) bool)}} from constant-speed sweeps."""
    out = {}
    for name, m in models().items():
        out[name] = {}
        for v_kmh in SPEEDS_KMH:
            v = v_kmh / 3.6
            r = sc.run(m, np.full(STEER_RAD.size, v), sc.cruise(v, STEER_RAD), 200)
            ay = r.ay_g[-25:].mean(axis=0)
            held = np.abs(r.speed_mps[-1] - v) < 1.5
            out[name][v_kmh] = (STEER_RAD, ay, held)
    return out


def plot_handling(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    colours = dict(zip(SPEEDS_KMH, ("tab:blue", "tab:orange", "tab:green"), strict=True))
    for name, style in (("ode", "--"), ("target", "-")):
        for v_kmh, (steer, ay, held) in data[name].items():
            ay_plot = np.where(held, ay, np.nan)  # a car that could not hold speed: no point
            ax.plot(np.rad2deg(steer), ay_plot, style, color=colours[v_kmh],
                    label=f"{name} {v_kmh:.0f} km/h")  # fmt: skip
    ax.set_xlabel("steering-wheel angle (deg)")
    ax.set_ylabel("steady lateral acceleration (g)")
    ax.set_title("Steady-state handling: ODE (dashed) vs target simulator (solid)")
    ax.grid(alpha=0.3)
    ax.legend(ncol=2, fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def handling_rows(data: dict) -> list[dict]:
    rows = []
    for v_kmh in SPEEDS_KMH:
        row = {"v_kmh": v_kmh}
        for name in ("ode", "target"):
            steer, ay, held = data[name][v_kmh]
            row[f"{name}_max_g"] = float(ay[held].max())
            row[f"{name}_steer_at_max_deg"] = float(np.rad2deg(steer[held][np.argmax(ay[held])]))
            # linear range: lateral g per steering-wheel degree at the smallest angle
            row[f"{name}_gain_g_per_deg"] = float(ay[0] / np.rad2deg(steer[0]))
        rows.append(row)
    return rows


# --- 2. closed loop ---------------------------------------------------------------------------


def laps_on(track: str, model: str, tracks_dir: str | None) -> dict:
    """One flying lap per car, one car per MU_GRID value, for one track and model."""
    from pia.env.driver import DriverConfig, ReferenceDriver, drive
    from pia.env.racing import make_core

    t0 = time.perf_counter()
    core = make_core(len(MU_GRID), track, model, tracks_dir, start="flying")
    drivers = [ReferenceDriver(core.track, DriverConfig(mu=mu)) for mu in MU_GRID]

    def policy(core):
        return np.stack([d.act(core)[i] for i, d in enumerate(drivers)])

    infos = drive(core, policy, core.cfg.max_episode_steps, max_laps=1)
    return {
        "track": core.track.name,
        "length_m": float(core.length_m),
        "lap_s": [i["lap_times_s"][0] if i["lap_times_s"] else math.nan for i in infos],
        "reason": [i["reason"] or "lap" for i in infos],
        "progress_m": [float(i["progress_m"]) for i in infos],
        "wall_s": time.perf_counter() - t0,
    }


def _laps_job(item: tuple[str, str], tracks_dir: str | None) -> tuple[str, str, dict | None]:
    track, model = item
    try:
        r = laps_on(track, model, tracks_dir)
    except (ValueError, FileNotFoundError) as e:
        print(f"# skip {track}: {e}", flush=True)
        return track, model, None
    print(f"# {track:8s} {model:6s} {r['wall_s']:.0f} s wall", flush=True)
    return track, model, r


def closed_loop(tracks: list[str], tracks_dir: str | None, jobs: int) -> dict:
    todo = [(t, m) for t in tracks for m in ("ode", "target")]
    job = functools.partial(_laps_job, tracks_dir=tracks_dir)
    if jobs > 1:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool:
            results = pool.map(job, todo, chunksize=1)
    else:
        results = [job(item) for item in todo]
    out: dict = {}
    for track, model, r in results:
        if r is not None:
            out.setdefault(track, {})[model] = r
    return {t: v for t, v in out.items() if len(v) == 2}


# --- the document -----------------------------------------------------------------------------


def fmt_result(lap: float, reason: str, progress: float) -> str:
    return f"{lap:.2f} s" if reason == "lap" else f"{reason} at {progress:.0f} m"


def document(ol: list[dict], hd: list[dict], cl: dict, elapsed_s: float) -> str:
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Sim-to-sim gap: Appendix C ODE vs the target simulator",
        "",
        f"Generated {stamp} by `python reference/sim_gap.py` in {elapsed_s:.0f} s (numpy "
        f"{np.__version__}, python {platform.python_version()}, {os.cpu_count()}-core "
        f"{platform.machine()} VM, shared with parallel work). Do not edit by hand; the "
        'method is in reference/target.md, "Sim-to-sim gap".',
        "",
        "## 1. Open loop: same commands, same start",
        "",
        f"Seeded ({SEED}) smooth random command sequences (pia.dynamics.target.scenarios."
        "smooth_random_controls; 'gentle' = steering / 3, brake / 2) from speeds uniform in "
        "10-60 m/s, heading 0 at the origin; each model shifts with pia.dynamics.gearbox.shift "
        "on its own rpm. Divergence = distance between the two cars' positions and "
        "|speed difference| at the horizon, over the sequences.",
        "",
        "| commands | horizon (s) | sequences | position median (m) | position p90 (m) | "
        "speed median (m/s) | speed p90 (m/s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ol:
        lines.append(
            f"| {r['family']} | {r['horizon_s']:.0f} | {r['n']} | {r['dpos_median_m']:.2f} | "
            f"{r['dpos_p90_m']:.2f} | {r['dv_median_mps']:.2f} | {r['dv_p90_mps']:.2f} |"
        )
    lines += [
        "",
        "## 2. Closed loop: the reference driver",
        "",
        "One flying lap (env start='flying') per driver setting; `mu` is DriverConfig.mu, "
        "the friction coefficient the driver's speed profile assumes (its aggressiveness; "
        f"default {MU_DEFAULT}). The driver's traction limit uses the ODE's tyre data "
        "(pia.env.driver), so it is a driver tuned on the ODE.",
        "",
        f"Left: the default driver (mu {MU_DEFAULT}). Right: the same driver at the largest "
        "mu of the grid that finishes on both models, so every track has a lap-time gap.",
        "",
        f"| track | circuit | length (m) | ODE, mu {MU_DEFAULT} | target, mu {MU_DEFAULT} | "
        "gap (%) | common mu | ODE lap (s) | target lap (s) | gap (%) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    i_def = MU_GRID.index(MU_DEFAULT)
    gaps, gaps_common = [], []
    for track, r in cl.items():
        o, t = r["ode"], r["target"]
        lo, lt = o["lap_s"][i_def], t["lap_s"][i_def]
        gap = 100.0 * (lt - lo) / lo if math.isfinite(lo) and math.isfinite(lt) else math.nan
        if math.isfinite(gap):
            gaps.append(gap)
        both = [
            i for i in range(len(MU_GRID)) if o["reason"][i] == "lap" and t["reason"][i] == "lap"
        ]
        common = "none | | |"
        if both:
            i = max(both)
            gc = 100.0 * (t["lap_s"][i] - o["lap_s"][i]) / o["lap_s"][i]
            gaps_common.append(gc)
            common = f"{MU_GRID[i]:.2f} | {o['lap_s'][i]:.2f} | {t['lap_s'][i]:.2f} | {gc:+.1f}"
        lines.append(
            f"| {track} | {o['track']} | {o['length_m']:.0f} | "
            f"{fmt_result(lo, o['reason'][i_def], o['progress_m'][i_def])} | "
            f"{fmt_result(lt, t['reason'][i_def], t['progress_m'][i_def])} | "
            f"{f'{gap:+.1f}' if math.isfinite(gap) else 'n/a'} | {common} |"
        )
    if gaps:
        lines.append(f"\nMean gap at mu {MU_DEFAULT}: {np.mean(gaps):+.1f} % over {len(gaps)} "
                     "tracks where both finish (positive: the target is slower).")  # fmt: skip
    if gaps_common:
        lines.append(f"Mean gap at the common mu: {np.mean(gaps_common):+.1f} % over "
                     f"{len(gaps_common)} tracks (range {min(gaps_common):+.1f} to "
                     f"{max(gaps_common):+.1f} %).")  # fmt: skip
    lines += [
        "",
        "Tuned on the ODE at the limit: the largest `mu` of the grid "
        f"{list(MU_GRID)} that still completes the lap on the ODE, driven on the target.",
        "",
        "| track | ODE-limit mu | ODE lap (s) | same driver on target | target-limit mu |",
        "|---|---|---|---|---|",
    ]
    for track, r in cl.items():
        o, t = r["ode"], r["target"]
        ok_o = [i for i, why in enumerate(o["reason"]) if why == "lap"]
        ok_t = [i for i, why in enumerate(t["reason"]) if why == "lap"]
        if not ok_o:
            lines.append(f"| {track} | none finishes | | | |")
            continue
        i = max(ok_o)
        mu_t = f"{MU_GRID[max(ok_t)]:.2f}" if ok_t else "none finishes"
        lines.append(
            f"| {track} | {MU_GRID[i]:.2f} | {o['lap_s'][i]:.2f} | "
            f"{fmt_result(t['lap_s'][i], t['reason'][i], t['progress_m'][i])} | {mu_t} |"
        )
    lines += [
        "",
        "## 3. Steady-state handling",
        "",
        "Constant-speed method: a PI throttle/brake loop holds the speed while the steering "
        "wheel ramps over 2 s to a fixed angle; lateral g averaged over the last second of "
        f"8 s; {STEER_RAD.size} angles from {np.rad2deg(STEER_RAD[0]):.0f} to "
        f"{np.rad2deg(STEER_RAD[-1]):.0f} deg; cars that cannot hold the speed within 1.5 m/s "
        "are left out. Plot: reference/figures/handling.png.",
        "",
        "| speed (km/h) | ODE max (g) | at (deg) | target max (g) | at (deg) | "
        "ODE gain (g/deg) | target gain (g/deg) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in hd:
        lines.append(
            f"| {r['v_kmh']:.0f} | {r['ode_max_g']:.2f} | {r['ode_steer_at_max_deg']:.0f} | "
            f"{r['target_max_g']:.2f} | {r['target_steer_at_max_deg']:.0f} | "
            f"{r['ode_gain_g_per_deg']:.4f} | {r['target_gain_g_per_deg']:.4f} |"
        )
    lines += ["", "![handling](figures/handling.png)", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks-dir", default=None, help="TUMFTM database: adds real circuits")
    ap.add_argument("--jobs", type=int, default=2, help="parallel processes for the laps")
    ap.add_argument("--quick", action="store_true", help="reduced smoke run, nothing written")
    ap.add_argument(
        "--laps-cache", default=None, help="JSON file of the lap results: read if present "
        "(skips the laps), else written; for re-rendering the tables only",
    )  # fmt: skip
    args = ap.parse_args()
    t0 = time.perf_counter()
    ol = open_loop(8 if args.quick else 64)
    print("# open loop done", flush=True)
    data = handling()
    hd = handling_rows(data)
    print("# handling done", flush=True)
    tracks = list(BUILTIN_TRACKS[:2] if args.quick else BUILTIN_TRACKS)
    if args.tracks_dir and not args.quick:
        tracks += list(REAL_TRACKS)
    cache = Path(args.laps_cache) if args.laps_cache else None
    if cache is not None and cache.exists():
        cl = json.loads(cache.read_text())
    else:
        cl = closed_loop(tracks, args.tracks_dir, args.jobs)
        if cache is not None:
            cache.write_text(json.dumps(cl))
    text = document(ol, hd, cl, time.perf_counter() - t0)
    print(text)
    if not args.quick:
        plot_handling(data, FIGURE)
        DOC.write_text(text)
        print(f"# wrote {DOC.relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
