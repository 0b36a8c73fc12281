"""Regenerate reference/sysid.md and reference/figures/sysid_replay.png (issue 19, sysid).

    python reference/sysid_report.py --data DIR [--params FILE] [--laps]

Collects the telemetry into DIR if it holds none (`cli.py sysid collect`, all built-in
split tracks), fits if FILE is absent (`cli.py sysid fit`, default FILE =
reference/sysid_f3_identified.json), then measures nominal vs identified ODE on the held-out
test tracks: open-loop replay of the recorded telemetry, the open-loop protocol of
reference/sim_gap.py (its command generators and seed), and with --laps the reference
driver's lap times (sim_gap.laps_on). Seeded throughout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import sim_gap  # noqa: E402  (reference/ is this script's folder)

from pia.commands import main as cli  # noqa: E402
from pia.commands.sysid import load  # noqa: E402
from pia.dynamics.ode import OdeDynamics  # noqa: E402
from pia.dynamics.protocol import CONTROL_DT_S  # noqa: E402
from pia.dynamics.target import TargetDynamics  # noqa: E402
from pia.dynamics.target import scenarios as sc  # noqa: E402
from pia.params import F3  # noqa: E402
from pia.sysid import report  # noqa: E402
from pia.sysid import telemetry as tm  # noqa: E402
from pia.sysid.params_file import load_car_params  # noqa: E402

DOC = ROOT / "reference" / "sysid.md"
FIGURE = ROOT / "reference" / "figures" / "sysid_replay.png"
PARAMS = ROOT / "reference" / "sysid_f3_identified.json"


METHOD = """## Method (pia/sysid; `cli.py sysid collect|fit|report`)

**Telemetry** (`pia/sysid/telemetry.py`). The target simulator (registry "target") drives,
per track, 4 cars on the optimal surface (reference driver; driver + 0.5 s steering steps of
+-25 deg every 2.5 s with throttle lifts; driver + a +-20 deg 0.3-2.5 Hz steering chirp;
driver + 0.6 s 70 % brake pulses every 3 s while it keeps steering: braking in turns) and
2 on 'dusty' (grip 0.86; driver and chirp: the low-grip runs), 30 s each from a seeded
random point of the racing line (env start='random'); a crash ends an episode early. The
env's own obs/action/reward go into one pia.store dataset per track and surface. The store
has no slot for per-step extras and keeps float32, so the state and the applied controls
go into a float64 sidecar `<track>-<surface>.sysid.npz` (state (sum(T+1), 6) = [X, Y, psi,
vx, vy, r], control (sum T, 4) = [delta_cmd, throttle, brake, gear] as the core applied it,
grip (sum T,), episode_length, manoeuvre); the manifest's `extra.sysid` records the
sidecar's name and SHA-256. Loading refuses (ValueError naming the file and episode)
NaN/inf, a stuck channel (X, Y, vx or r constant over > 2 s), an episode shorter than a
window, a shape mismatch, a sidecar whose digest differs from its manifest.

**Model** (`pia/dynamics/ode_jax.py`). The Appendix C ODE of pia/dynamics/ode_spec.py transcribed to
JAX with the same equations, low-speed regularisation and clipping (reference/ode.md,
decisions 1-11), RK4 with two 20 ms substeps per 25 Hz period, `lax.scan` over periods,
float64 in a scoped `jax.enable_x64`. tests/test_ode_jax.py: equal to the NumPy spec
within 1e-9 m / 1e-10 m/s after 1 and 50 steps for 400 random states and controls (standstill,
reversing, sliding, out-of-range pedals and gears), for F3 and for another car (measured
max difference ~1e-13).

**What is fitted, and why** (`FIT_PARAMS` in pia/sysid/fit.py). The parameters a user would
identify on a car whose mass, geometry, gearing and steering ratio are known from the data
sheet: tyre B, C, D, E front and rear (C.4: the grip and cornering stiffness the handling
depends on most); drag C_D and downforce C_L and its front share eta (C.3, C.6: top speed,
load, balance); the brake coefficients C_Bf, C_Br (C.6); a drivetrain scale on the Table 5
torque map (C.5: the engine's delivered torque; the gear ratios are known); the rear
longitudinal capacity D_r^x (C.6/C.7: traction). Not fitted: mass, inertia, l_f/l_r, gear
ratios, steering ratio (measured on a real car, and the target takes them from Tables 3-5);
S_h, S_v (zero for a symmetric slick); D_f^x = 5.6 (the front only brakes and this bound
never acts); **rolling resistance**, which Appendix C does not have (no CarParams field:
`dynamics="ode"` could not use it; the target's 0.015 m g ~ 84 N and its engine braking are
structural differences the fitted drag and brakes can only partly absorb).

**Fit** (`pia/sysid/fit.py`). Multiple shooting: windows of 100 periods (4 s) every 50
periods (chosen on the validation tracks' 5 s replay error among 1, 2 and 4 s windows and
300-1200 Adam steps: reference/sysid_sweep.md; the first fit, 2026-12-15, used 1 s windows
and 300 steps), starting from the measured state, with the recorded controls; windows where the
speed drops below 5 m/s are left out (the ODE's kinematic blend). Loss: per window the mean
of ((ODE - measured) / scale)^2 over steps and channels, scale = 0.5 m, 0.5 m, 0.02 rad,
0.5 m/s, 0.2 m/s, 0.05 rad/s, then a Cauchy robustification c log(1 + e / c), c = 1 (on
the nominal ODE 1 % of the windows, spins, held 90 % of the plain mean square). Parameters
theta = lo + (hi - lo) sigmoid(z) between physical bounds; optax.adam on z, 64 windows per
step (seeded), full train/validation loss every 25 steps; the iterate with the lowest
validation loss (validation = other training tracks) is kept. A fit whose validation loss is
not at least 5 % below the nominal's is refused ("did not converge", nothing written).
Uncertainty: H = Hessian of the training loss at the optimum (central differences of the
autodiff gradient: jax.hessian compiles a ~3x larger program, ~3 min on this CPU; a slow
test checks the two agree), cov = 2 L / N_w H^-1 with the N_w windows counted as independent
samples; parameters loading on a direction with eigenvalue < 1e-8 of the largest are marked
not identified. This is an optimistic (local, model-error-blind) estimate.

**Output**. `cli.py sysid fit --out FILE` writes JSON (format pia-sysid-params v1): the full
CarParams and its digest, the fitted values with nominal, std and bounds, the correlation
matrix, the loss history, and provenance (sidecar files with SHA-256 and a digest over them,
code commit, versions, fit settings, tracks). `pia.sysid.params_file.load_car_params(FILE)`
returns the CarParams; the env runs it as `dynamics=OdeDynamics(params=...)` (make_core /
RacingEnv accept a Dynamics object), and the pipeline generates its ODE datasets with it
through `--buffer.ode_params FILE` (the manifests record the identified car's digest).
"""


def sim_gap_open_loop(cars: dict, n: int = 64) -> list[dict]:
    """reference/sim_gap.py's open-loop protocol (same seed, command generators, start
    speeds, horizons) with the ODE cars given, each against the target simulator."""
    steps = int(round(max(sim_gap.HORIZONS_S) / CONTROL_DT_S))
    rows = []
    for family, make in (("gentle", sim_gap.gentle_commands),
                         ("aggressive", sc.smooth_random_controls)):  # fmt: skip
        rng = np.random.default_rng(sim_gap.SEED)
        speed0 = rng.uniform(10.0, 60.0, n)
        cmd = make(rng, n, steps)
        tgt = sc.run(TargetDynamics(), speed0, sc.scripted(cmd), steps)
        for name, car in cars.items():
            r = sc.run(OdeDynamics(car), speed0, sc.scripted(cmd), steps)
            for h in sim_gap.HORIZONS_S:
                t = int(round(h / CONTROL_DT_S))
                d = np.linalg.norm(r.states[t, :, :2] - tgt.states[t, :, :2], axis=1)
                rows.append(
                    {
                        "family": family,
                        "model": name,
                        "horizon_s": h,
                        "median": float(np.median(d)),
                        "p90": float(np.quantile(d, 0.9)),
                    }
                )
    return rows


def laps(cars: dict, tracks: tuple[str, ...]) -> dict:
    """{track: {model: sim_gap.laps_on result}} for the target and each ODE car."""
    out = {}
    for track in tracks:
        out[track] = {"target": sim_gap.laps_on(track, "target", None)}
        for name, car in cars.items():
            out[track][name] = sim_gap.laps_on(track, OdeDynamics(car), None)
        print(f"# laps {track} done", flush=True)
    return out


def plot_replay(episode, cars: dict, path: Path, start_s: float = 4.0, seconds: float = 8.0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pia.dynamics import ode_jax

    s, H = int(start_s / CONTROL_DT_S), int(seconds / CONTROL_DT_S)
    meas = episode.states[s : s + H + 1]
    t = np.arange(H + 1) * CONTROL_DT_S
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    ax[0].plot(meas[:, 0], meas[:, 1], "k-", lw=2, label="target telemetry")
    for (name, car), style in zip(cars.items(), ("--", "-"), strict=True):
        xs = ode_jax.rollout(car, meas[0], episode.controls[s : s + H], episode.grip[s])
        ax[0].plot(xs[:, 0], xs[:, 1], style, label=f"{name} ODE")
        ax[1].plot(t, np.hypot(xs[:, 3], xs[:, 4]), style, label=name)
        ax[2].plot(t, xs[:, 5], style, label=name)
    ax[1].plot(t, np.hypot(meas[:, 3], meas[:, 4]), "k-", lw=2, label="telemetry")
    ax[2].plot(t, meas[:, 5], "k-", lw=2, label="telemetry")
    ax[0].set(xlabel="X (m)", ylabel="Y (m)", title="path", aspect="equal")
    ax[1].set(xlabel="time (s)", ylabel="speed (m/s)", title="speed")
    ax[2].set(xlabel="time (s)", ylabel="yaw rate (rad/s)", title="yaw rate")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"{seconds:.0f} s open loop from the measured state: {episode.source} "
                 f"({episode.track}, {episode.manoeuvre}), recorded controls")  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def lap_gap_rows(cl: dict) -> list[dict]:
    """Per track, default driver (mu 1.15): lap times and gaps target vs each ODE."""
    i = sim_gap.MU_GRID.index(sim_gap.MU_DEFAULT)
    rows = []
    for track, r in cl.items():
        row = {"track": track}
        for m, v in r.items():
            row[m] = v["lap_s"][i] if v["reason"][i] == "lap" else math.nan
            row[f"{m}_end"] = sim_gap.fmt_result(v["lap_s"][i], v["reason"][i], v["progress_m"][i])
        rows.append(row)
    return rows


GRIP_FAMILY = """## Grip-parameterised ODE family (`--buffer.ode_grip_range LO HI`)

**What the flag does.** Every episode of the pipeline's ODE datasets (the reference driver's
and SAC's; never the target simulator's) draws a grip scale uniformly in [LO, HI] at its
reset, from a generator of each car seeded with the car's seed and a stream of its own
(`pia.env.core.GRIP_STREAM`: the start poses stay those of the nominal data), and the
dynamics run on surface grip x scale for the whole episode (`EnvConfig.grip_scale_range`;
the ODE's tyre peaks D, lateral and longitudinal, scale with it, C.4). The observation is
unchanged (125 channels, no grip): the agent must infer the grip from how the car responds,
as in Assetto Corsa. Each dataset records the scale per episode (field `episode_grip`,
`Dataset.episode_param("grip")`, reference/store.md "Per-episode parameters") and the range
in its manifest (`extra.grip_scale_range`); config.json records the flag, so a run directory
built with another range is refused. It combines with `--buffer.ode_params` (the identified
car's grip is then what varies).

**Range.** Default (1, 1): the nominal car, nothing drawn, the data exactly as before.
Appendix B.2's surfaces are optimal 1.00, green 0.94 (rising with laps) and dusty 0.86, so
e.g. `--buffer.ode_grip_range 0.8 1.05` covers both low-grip surfaces with a margin either
side. The flag refuses LO > HI and values outside [0.5, 1.2] (beyond any AC surface either
way; the Table 4 tyre model is not extrapolated to ice).

**The driver** is not told the episode's grip (`_driver_policy` in pia/pipeline/buffer.py):
its actions depend only on what it observes, so they do not leak the hidden grip to a
learner; its margin (mu 1.05) still laps the oval and redwood from a standing start at grip
0.8 (measured, nominal ODE). SAC learns one policy over the whole family, as it would on AC.

**Checked** (tests/test_grip_family.py): grips recorded per episode, in the range, varying,
the same for the same seed; a recorded episode equals a direct env run at its grip (and not
one at grip 1); the same steering at a flying start on the oval reaches 0.707 x the peak
lateral acceleration at grip 0.7 as at 1.0; the default leaves the env goldens and the
datasets' fingerprints unchanged.

**The comparison, not run yet** (`cli.py experiment grip`, issue 19; no result exists and
none is claimed here): (a) target data only (PIA-MBRL-AC), (b) plus nominal ODE data
(PIA-MBRL-ODE), (c) plus the grip family (0.8-1.05), (d) plus the identified ODE
(reference/sysid_f3_identified.json) as rows, the same 6 target datasets per seed, one stage
B per row and seed shared by every task. Tasks: sequoia's optimal, green and dusty surfaces
(the paper's SIL rows) and the oval optimal and dusty. The oval is there because it is the
only built-in track where agents lap at this scale (rq1: 2 of 3 PIA-MBRL-ODE seeds; on
sequoia no model passes the first hairpin, Table 10's null result), so the question "does
the family close at least half of the optimal -> dusty lap-time loss that the nominal ODE
leaves?" can only be answered there: `cli.py experiment grip --preset default --tasks oval
oval-dusty` (rq1's PIA-MBRL-ODE and -AC oval cells count as done; 39 dataset cells and 18
run cells for 3 seeds, about 7 core-hours on this 2-core VM; `--only-seeds S` runs a seed at
a time).

"""
"""Text of the grip-family section (no measurement here: the flag and what it does)."""


def document(blob: dict, tel_rows: list, ol: dict, sg: list, cl: list | None, el: float) -> str:
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    prov, loss = blob["provenance"], blob["loss"]
    L = [
        "# System identification: the Appendix C ODE fitted to the target simulator",
        "",
        f"Generated {stamp} by `python reference/sysid_report.py` in {el:.0f} s (numpy "
        f"{np.__version__}, python {platform.python_version()}, {os.cpu_count()}-core VM "
        "shared with parallel work). Tables and numbers below are measured; do not edit "
        "by hand; the method section is text of the generator.",
        "",
        METHOD,
        "## Telemetry",
        "",
        "| file | split | episodes | steps (25 Hz) |",
        "|---|---|---|---|",
        *[f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} |" for r in tel_rows],
        "",
        f"Data digest {prov['data_digest'][:16]}, code {prov['code_commit'][:12]}; fit "
        f"tracks {', '.join(prov['train_tracks'])}; validation {', '.join(prov['val_tracks'])}; "
        f"held out (test split) {', '.join(tm.TEST_TRACKS)}.",
        "",
        "## Identified parameters",
        "",
        f"Loss (robust mean square, CHANNEL_SCALE units): nominal train {loss['nominal_train']:.4g}"
        f" / validation {loss['nominal_val']:.4g}; best iterate {loss['best_iteration']}: "
        f"train {loss['best_train']:.4g} / validation {loss['best_val']:.4g} "
        f"({loss['train_windows']} / {loss['val_windows']} windows of "
        f"{prov['fit_config']['window_steps']} steps; {prov['fit_config']['steps']} Adam "
        "iterations). std: Hessian standard error (Method); 'n/i': the "
        "parameter loads on a direction the data do not determine.",
        "",
        "| parameter | unit | nominal (Tables 3-5) | identified | std | bounds |",
        "|---|---|---|---|---|---|",
    ]
    for name, f in blob["fitted"].items():
        std = f"{f['std']:.3g}" if f["std"] is not None else "n/i"
        L.append(f"| {name} | {f['unit']} | {f['nominal']:.4g} | {f['value']:.4g} | {std} | "
                 f"{f['lo']:g} .. {f['hi']:g} |")  # fmt: skip
    L += [
        "",
        "## Open loop on the held-out tracks (replay of recorded telemetry)",
        "",
        "From the measured state every 2 s of each held-out episode, the NumPy ODE "
        "(pia.dynamics.ode.step) replays the recorded controls (gear included); error = "
        "distance to the measured position and |speed difference| at the horizon.",
        "",
        report.format_table(ol["test"]),
        "",
        "Validation tracks (used for the best iterate, not for gradients):",
        "",
        report.format_table(ol["val"]),
        "",
        "## Open loop, reference/sim_gap.py protocol",
        "",
        "sim_gap.py's seeded command sequences (64, seed 5, start speeds 10-60 m/s from the "
        "origin; each model shifts on its own rpm), each ODE against the target: position "
        "divergence (m) at the horizon.",
        "",
        "| commands | horizon (s) | nominal median | nominal p90 | identified median | "
        "identified p90 | median ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    for fam in ("gentle", "aggressive"):
        for h in sim_gap.HORIZONS_S:
            n = next(r for r in sg if r["family"] == fam and r["model"] == "nominal"
                     and r["horizon_s"] == h)  # fmt: skip
            i = next(r for r in sg if r["family"] == fam and r["model"] == "identified"
                     and r["horizon_s"] == h)  # fmt: skip
            L.append(
                f"| {fam} | {h:.0f} | {n['median']:.2f} | {n['p90']:.2f} | "
                f"{i['median']:.2f} | {i['p90']:.2f} | {n['median'] / i['median']:.2f} |"
            )
    t5 = {r["model"]: r["dpos_median_m"] for r in ol["test"] if r["horizon_s"] == 5.0}
    L += [
        "",
        f"Target 1 (issue 19): 5 s open-loop error at least 3x smaller on held-out "
        f"tracks. Measured (telemetry replay, median): {t5['nominal']:.2f} m -> "
        f"{t5['identified']:.2f} m, ratio {t5['nominal'] / t5['identified']:.2f}.",
        "",
    ]
    L += ["## Reference-driver lap times on the held-out tracks", ""]
    if cl is None:
        L += ["Not measured in this run (CPU budget): `python reference/sysid_report.py "
              "--data DIR --laps` adds them (sim_gap.laps_on on the test tracks, target and "
              "both ODEs, ~10 min on a free 2-core machine).", ""]  # fmt: skip
    else:
        L += ["| track | target | nominal ODE | gap (%) | identified ODE | gap (%) |",
              "|---|---|---|---|---|---|"]  # fmt: skip
        gaps = []
        for r in cl:
            g = {m: 100 * (r["target"] - r[m]) / r[m] for m in ("nominal", "identified")}
            cell = {m: "-" if math.isnan(v) else f"{v:+.1f}" for m, v in g.items()}
            L.append(
                f"| {r['track']} | {r['target_end']} | {r['nominal_end']} | "
                f"{cell['nominal']} | {r['identified_end']} | {cell['identified']} |"
            )
            if not any(math.isnan(v) for v in g.values()):
                gaps.append((abs(g["nominal"]), abs(g["identified"])))
        L.append("")
        if gaps:
            nom, ide = (float(np.mean(c)) for c in zip(*gaps, strict=True))
            verdict = "met" if ide <= nom / 2 else "not met"
            L += [f"Mean |gap| over the {len(gaps)} tracks where the driver laps in all three "
                  f"models: nominal {nom:.2f} %, identified {ide:.2f} % "
                  f"({nom / max(ide, 1e-9):.1f}x smaller). Target 2 (issue 19): the gap at "
                  f"least halved: **{verdict}** on average; per track in the table (a '-' "
                  "gap: the driver, tuned to the ODE, does not lap the target there).",
                  ""]  # fmt: skip
    L += ["## Telemetry vs both ODEs", "", "![replay](figures/sysid_replay.png)", ""]
    L += [GRIP_FAMILY]
    return "\n".join(L)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="telemetry folder (collected if empty)")
    ap.add_argument("--params", default=str(PARAMS), help="parameter JSON (fitted if absent)")
    ap.add_argument("--laps", action="store_true", help="also the reference-driver lap times")
    args = ap.parse_args()
    t0 = time.perf_counter()
    data = Path(args.data)
    if not list(data.glob(f"*{tm.SIDECAR_SUFFIX}")):
        cli(["sysid", "collect", "--data", str(data)])
    if not Path(args.params).exists() and cli(
        ["sysid", "fit", "--data", str(data), "--out", args.params]
    ):
        raise SystemExit("fit did not converge: no report")
    blob = json.loads(Path(args.params).read_text())
    ident = load_car_params(args.params)
    cars = {"nominal": F3, "identified": ident}
    tel_rows = []
    for split, tracks in (("fit", tuple(blob["provenance"]["train_tracks"])),
                          ("validation", tuple(blob["provenance"]["val_tracks"])),
                          ("held out", tm.TEST_TRACKS)):  # fmt: skip
        for p in tm.find_sidecars(data, tracks):
            eps = tm.load_sidecar(p, 1)
            tel_rows.append((p.name, split, len(eps), sum(e.controls.shape[0] for e in eps)))
    ol = {}
    for key, tracks in (("test", tm.TEST_TRACKS), ("val", tuple(blob["provenance"]["val_tracks"]))):
        eps, _ = load(str(data), tracks, 1)
        ol[key] = report.open_loop_table(eps, cars)
    print("# replay done", flush=True)
    test_eps, _ = load(str(data), tm.TEST_TRACKS, 1)
    longest = max(test_eps, key=lambda e: e.controls.shape[0])
    plot_replay(longest, cars, FIGURE)
    sg = sim_gap_open_loop(cars)
    print("# sim_gap protocol done", flush=True)
    cl = lap_gap_rows(laps(cars, tm.TEST_TRACKS)) if args.laps else None
    text = document(blob, tel_rows, ol, sg, cl, time.perf_counter() - t0)
    DOC.write_text(text)
    print(text)
    print(f"# wrote {DOC.relative_to(ROOT)}, {FIGURE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
