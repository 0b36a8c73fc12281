"""Choose the system-identification fit settings on the validation tracks (issue 19).

    python reference/sysid_sweep.py --data DIR [--out runs/sysid/sweep] [--only NAME ...]

Fits the Appendix C ODE (`cli.py sysid fit`, the default train/validation tracks) with each
setting of SETTINGS (shooting-window length, Adam iterations) and scores each fit by the
open-loop replay error of the *validation* tracks at 5 s (the horizon of the issue's target)
and 1 s. The held-out test tracks are not read: choosing on them would make their error a
training number. Writes reference/sysid_sweep.md (the table, the choice, the machine) and
keeps each fit's JSON under --out, so a rerun skips the fits that exist.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cli import main as cli  # noqa: E402
from pia.commands.sysid import load  # noqa: E402
from pia.params import F3  # noqa: E402
from pia.sysid import report  # noqa: E402
from pia.sysid.params_file import load_car_params  # noqa: E402

DOC = ROOT / "reference" / "sysid_sweep.md"
VAL_TRACKS = ("fir", "ginkgo")
"""`cli.py sysid fit`'s default validation tracks (the scoring set)."""

SETTINGS = {
    # name: (window_steps, stride_steps, Adam steps); stride about half the window
    "w25-s300": (25, 12, 300),  # the settings of the first fit (reference/sysid.md, 2026-12-15)
    "w25-s1200": (25, 12, 1200),
    "w50-s600": (50, 25, 600),
    "w50-s1200": (50, 25, 1200),
    "w100-s600": (100, 50, 600),
    "w150-s600": (150, 75, 600),  # added after w100 led: does the trend go on?
    "w200-s600": (200, 100, 600),
}


OUTCOME = {1: "did not converge", 2: "refused: an episode shorter than the window"}
"""`cli.py sysid fit`'s exit codes other than 0, as the table says them (2: its input check;
the telemetry's crash-ended episodes are as short as 133 steps)."""


def fit_one(name: str, data: Path, out: Path) -> tuple[Path, float, int]:
    """The fit of setting `name` (skipped if its JSON exists); (path, wall seconds, exit code)."""
    path, timing = out / f"{name}.json", out / f"{name}.wall_s"
    if path.exists():
        return path, float(timing.read_text()) if timing.exists() else float("nan"), 0
    w, stride, steps = SETTINGS[name]
    t0 = time.perf_counter()
    code = cli(["sysid", "fit", "--data", str(data), "--out", str(path), "--window-steps",
                str(w), "--stride-steps", str(stride), "--steps", str(steps)])  # fmt: skip
    wall = time.perf_counter() - t0
    if code == 0:
        timing.write_text(f"{wall:.1f}\n")  # beside the fit: its JSON stays the CLI's
    return path, wall, code


def score(path: Path, episodes: list) -> dict[float, dict]:
    """Validation open-loop rows of the fitted car, by horizon."""
    rows = report.open_loop_table(episodes, {"fit": load_car_params(path)})
    return {r["horizon_s"]: r for r in rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="telemetry folder (`cli.py sysid collect`)")
    ap.add_argument("--out", default="runs/sysid/sweep", help="folder of the fits' JSON")
    ap.add_argument("--only", nargs="*", default=list(SETTINGS), help="settings to fit")
    args = ap.parse_args()
    unknown = set(args.only) - set(SETTINGS)
    if unknown:
        raise SystemExit(f"--only: unknown settings {sorted(unknown)}; known {list(SETTINGS)}")
    data, out = Path(args.data), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    val, _ = load(str(data), VAL_TRACKS, 1)
    nominal = {r["horizon_s"]: r for r in report.open_loop_table(val, {"nominal": F3})}
    rows = []
    for name in SETTINGS:
        path, code = out / f"{name}.json", None
        if name in args.only:
            path, _, code = fit_one(name, data, out)
        if not path.exists():
            rows.append((name, None, OUTCOME.get(code, "not run"), None))
            continue
        blob = json.loads(path.read_text())
        timing = out / f"{name}.wall_s"
        wall = float(timing.read_text()) if timing.exists() else float("nan")
        rows.append((name, blob, score(path, val), wall))
        print(f"# {name}: validation 5 s median {rows[-1][2][5.0]['dpos_median_m']:.2f} m",
              flush=True)  # fmt: skip
    done = [r for r in rows if r[1] is not None]
    best = min(done, key=lambda r: r[2][5.0]["dpos_median_m"])[0] if done else None
    DOC.write_text(document(rows, nominal, best))
    print(DOC.read_text())


def document(rows: list, nominal: dict, best: str | None) -> str:
    n5, n1 = nominal[5.0], nominal[1.0]
    L = ["# System identification: choosing the fit settings on the validation tracks", "",
         f"Generated {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC by `python "
         f"reference/sysid_sweep.py` ({platform.processor() or platform.machine()}, python "
         f"{platform.python_version()}). Measured; do not edit by hand.", "",
         "Each setting is one `cli.py sysid fit` (train alder, birch, cedar, dogwood, elm; the "
         "best iterate by validation loss, as always), scored by the open-loop replay of the "
         f"validation tracks' telemetry ({', '.join(VAL_TRACKS)}; never the held-out oval, "
         "redwood, sequoia): position error at 5 s and 1 s, median and p90 over the starts. "
         "The setting with the lowest 5 s median becomes `FitConfig`'s default and the fit of "
         "reference/sysid.md.", "",
         "| setting | window (steps) | stride | Adam steps | best iterate | 5 s median (m) | "
         "5 s p90 (m) | 1 s median (m) | wall (s) |",
         "|---|---|---|---|---|---|---|---|---|",
         f"| nominal ODE | - | - | - | - | {n5['dpos_median_m']:.2f} | {n5['dpos_p90_m']:.2f} | "
         f"{n1['dpos_median_m']:.2f} | - |"]  # fmt: skip
    for name, blob, sc, wall in rows:
        w, stride, steps = SETTINGS[name]
        if blob is None:
            L.append(f"| {name} | {w} | {stride} | {steps} | {sc} | - | - | - | - |")
            continue
        it = blob["loss"]["best_iteration"]
        mark = "**" if name == best else ""
        L.append(f"| {mark}{name}{mark} | {w} | {stride} | {steps} | {it} | "
                 f"{sc[5.0]['dpos_median_m']:.2f} | {sc[5.0]['dpos_p90_m']:.2f} | "
                 f"{sc[1.0]['dpos_median_m']:.2f} | {wall:.0f} |")  # fmt: skip
    if best:
        L += ["", f"Chosen: **{best}** (lowest validation 5 s median)."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
