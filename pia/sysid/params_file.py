"""The identified-parameter file (JSON) and its loader into a CarParams.

Format "pia-sysid-params" v1:
    car_params   the complete CarParams (CarParams.to_dict()), so nothing else is needed
    car_digest   CarParams.digest() of it (checked on load)
    fitted       per FIT_PARAMS name: value, nominal, std (null: not identifiable), lo, hi, unit
    loss         nominal / final train and validation loss, best iteration, history rows
    provenance   telemetry files with SHA-256 and a digest over them, code commit, versions,
                 fit settings, train/validation tracks

The environment runs it as `OdeDynamics(params=load_car_params(path))` (make_core and
RacingEnv accept a Dynamics object for `dynamics=`); the registry name "ode" alone always
means pia.params.F3.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from pia.params import CarParams, Pacejka

FORMAT = "pia-sysid-params"
VERSION = 1


def data_digest(files: list[tuple[str, str]]) -> str:
    """SHA-256 over the sorted (name, sha256) pairs of the telemetry files."""
    blob = json.dumps(sorted(files)).encode()
    return hashlib.sha256(blob).hexdigest()


def _num(x: float) -> float | None:
    return None if not math.isfinite(float(x)) else float(x)


def write_params(path: Path, car: CarParams, result, fit_params, provenance: dict) -> None:
    """Write the file (atomically: a temp file renamed into place)."""
    fitted = {
        p.name: {"value": float(v), "nominal": float(v0), "std": _num(s), "lo": p.lo, "hi": p.hi,
                 "unit": p.unit}
        for p, v, v0, s in zip(fit_params, result.theta, result.theta0, result.std, strict=True)
    }  # fmt: skip
    h = result.history
    blob = {
        "format": FORMAT,
        "version": VERSION,
        "car_params": car.to_dict(),
        "car_digest": car.digest(),
        "fitted": fitted,
        "correlation": [[_num(c) for c in row] for row in np.asarray(result.corr)],
        "loss": {
            "nominal_train": h[0][1],
            "nominal_val": h[0][2],
            "best_iteration": result.best_iteration,
            "best_train": next(r[1] for r in h if r[0] == result.best_iteration),
            "best_val": next(r[2] for r in h if r[0] == result.best_iteration),
            "train_windows": result.train_windows,
            "val_windows": result.val_windows,
            "history": [list(r) for r in h],
        },  # fmt: skip
        "provenance": provenance,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(blob, indent=1, allow_nan=False) + "\n")
    tmp.replace(path)


def load_car_params(path: str | Path) -> CarParams:
    """The CarParams of an identified-parameter file; ValueError naming the file if it is
    not one, or if its values do not match its recorded digest."""
    path = Path(path)
    try:
        blob = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    if blob.get("version") != VERSION:
        raise ValueError(f"{path}: version {blob.get('version')!r}, this code reads {VERSION}")
    d = dict(blob["car_params"])
    names = {f.name for f in dataclasses.fields(CarParams)}
    if set(d) != names:
        diff = sorted(set(d) ^ names)
        raise ValueError(f"{path}: car_params fields differ from CarParams: {diff}")
    for tyre in ("tire_front", "tire_rear"):
        d[tyre] = Pacejka(**d[tyre])
    for key in ("gear_ratios", "torque_map_rpm", "torque_map_nm"):
        d[key] = tuple(d[key])
    car = CarParams(**d)
    if car.digest() != blob.get("car_digest"):
        raise ValueError(f"{path}: car_params do not match car_digest {blob.get('car_digest')}")
    return car
