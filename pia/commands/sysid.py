"""`cli.py sysid collect|fit|report`: identify the Appendix C ODE's parameters from
target-simulator telemetry (pia.sysid, reference/sysid.md).

    collect  drive the reference driver + excitation manoeuvres on tracks with the target
             simulator; write store datasets and float64 state/control sidecars to --data
    fit      multiple-shooting Adam fit on --train tracks, validated on --val tracks; writes
             the parameter JSON (--out) only if the fit converged
    report   open-loop replay error of nominal vs identified ODE on --tracks (held out)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from pia.sysid import telemetry as tm
from pia.sysid.fit import FitConfig


def _tracks(text: str) -> tuple[str, ...]:
    return tuple(t for t in text.split(",") if t)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sysid",
        help="system identification of the ODE from target data",
        description=__doc__,
        formatter_class=argparse.RawTextHelpFormatter,
    )
    sub = p.add_subparsers(dest="sysid_command", required=True)
    all_tracks = ",".join(tm.TRAIN_TRACKS + tm.VAL_TRACKS + tm.TEST_TRACKS)
    c = sub.add_parser("collect", help="record target telemetry (store + sidecars)")
    c.add_argument("--data", required=True, help="output folder")
    c.add_argument("--tracks", default=all_tracks, help="comma-separated built-in tracks")
    c.add_argument("--seconds", type=float, default=30.0, help="episode length, s")
    c.add_argument("--cars", type=int, default=1, help="cars per manoeuvre and surface")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=run_collect)
    f = sub.add_parser("fit", help="fit the ODE parameters; write the parameter JSON")
    f.add_argument("--data", required=True, help="folder written by sysid collect")
    f.add_argument("--train", default=",".join(tm.TRAIN_TRACKS), help="fit tracks")
    f.add_argument("--val", default=",".join(tm.VAL_TRACKS), help="validation tracks")
    f.add_argument("--out", required=True, help="parameter JSON to write")
    for name, fld in FitConfig.__dataclass_fields__.items():
        f.add_argument(f"--{name.replace('_', '-')}", type=type(fld.default), default=fld.default,
                       help=f"FitConfig.{name}")  # fmt: skip
    f.set_defaults(func=run_fit)
    r = sub.add_parser("report", help="open-loop error, nominal vs identified, held out")
    r.add_argument("--data", required=True, help="folder written by sysid collect")
    r.add_argument("--params", required=True, help="parameter JSON written by sysid fit")
    r.add_argument("--tracks", default=",".join(tm.TEST_TRACKS), help="held-out tracks")
    r.add_argument("--json", action="store_true", help="print the rows as JSON")
    r.set_defaults(func=run_report)


def run_collect(args) -> int:
    tm.collect(_tracks(args.tracks), Path(args.data), args.seconds, args.cars, args.seed)
    return 0


def load(data: str, tracks: tuple[str, ...], min_steps: int) -> tuple[list, list]:
    """(episodes, [(file name, sha256)]) of the tracks' sidecars, every one checked."""
    episodes, files = [], []
    for path in tm.find_sidecars(Path(data), tracks):
        episodes += tm.load_sidecar(path, min_steps)
        files.append((path.name, tm.file_sha256(path)))
    return episodes, files


def run_fit(args) -> int:
    import jax
    import optax

    import pia
    from pia.checkpoint import code_commit
    from pia.params import F3
    from pia.sysid import fit as F
    from pia.sysid import params_file as pf

    cfg = FitConfig(**{n: getattr(args, n) for n in FitConfig.__dataclass_fields__})
    train_tracks, val_tracks = _tracks(args.train), _tracks(args.val)
    if set(train_tracks) & set(val_tracks):
        raise ValueError(f"--train and --val share tracks {set(train_tracks) & set(val_tracks)}")
    tr, tr_files = load(args.data, train_tracks, cfg.window_steps)
    va, va_files = load(args.data, val_tracks, cfg.window_steps)
    train, val = F.make_windows(tr, cfg), F.make_windows(va, cfg)
    print(f"sysid fit: {train.count} train windows ({len(tr)} episodes), {val.count} "
          f"validation windows ({len(va)} episodes), {len(F.FIT_PARAMS)} parameters")  # fmt: skip
    try:
        result = F.fit(F3, train, val, cfg)
    except F.FitNotConverged as err:
        print(f"sysid fit: did not converge: {err}; nothing written")
        return 1
    car = F.car_of_theta(F3, result.theta)
    files = tr_files + va_files
    prov = {
        "data": [{"file": n, "sha256": h} for n, h in files], "data_digest": pf.data_digest(files),
        "code_commit": code_commit(), "pia_version": pia.__version__,
        "jax_version": jax.__version__, "optax_version": optax.__version__,
        "base_car_digest": F3.digest(), "fit_config": dataclasses.asdict(cfg),
        "train_tracks": list(train_tracks), "val_tracks": list(val_tracks),
    }  # fmt: skip
    pf.write_params(Path(args.out), car, result, F.FIT_PARAMS, prov)
    for p, v0, v, s in zip(F.FIT_PARAMS, result.theta0, result.theta, result.std, strict=True):
        print(f"  {p.name:22s} nominal {v0:10.4g}  identified {v:10.4g} +- {s:.2g}")
    print(f"sysid fit: wrote {args.out}")
    return 0


def run_report(args) -> int:
    from pia.params import F3
    from pia.sysid import report
    from pia.sysid.params_file import load_car_params

    car = load_car_params(args.params)
    episodes, _ = load(args.data, _tracks(args.tracks), 1)
    rows = report.open_loop_table(episodes, {"nominal": F3, "identified": car})
    print(json.dumps(rows, indent=1) if args.json else report.format_table(rows))
    return 0
