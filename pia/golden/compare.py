"""The one comparison of arrays with golden arrays: every golden test and the check of a
foreign implementation (`cli.py golden SET --actual DIR`) call `compare`.

A tolerance entry (the sidecar's `tolerances`, reference/porting.md) is

    {"atol": 1e-6, "rtol": 1e-9, "unit": "m", "reason": "why this size"}
    (+ optional "last_axis": [indices], "period": 6.283185307179586)

and a value passes when |actual - golden| <= atol + rtol |golden|; atol = rtol = 0 means
equal (also for bool, int and str arrays, which are never compared approximately). NaN must
sit where the golden has NaN, and an infinity must be the same infinity. `period` compares
angles modulo it (a heading of -pi equals one of +pi). The entry's key names the array:
`"states"`, or `"states:position"` with `last_axis` listing the entries of the last axis
that the part covers (the parts of one array must cover its last axis exactly once);
`"*"` applies to every array of the golden set without an entry of its own (parameters).

The report of a failure names the label (the golden file), the entry, how many values are
off, the rule, the first bad index and the worst one, with axis names and labels where the
sidecar gives them (`arrays[name]["axes"]`: one name per axis; `["labels"]`: axis name ->
the names of its entries): for example `golden/ode/ode/slalom.npz: states:position: 3 of
502 values out of tolerance (|diff| <= 1e-06 + 1e-09 |golden| m); first at index (101, 0,
0) (step 101, car 0, field 0 (X_m)): got ..., golden ... (|diff| ... > ...); worst at ...`.
Only NumPy is used, so a port can copy this file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

TOLERANCE_KEYS = ("atol", "rtol", "unit", "reason")
"""Every tolerance entry has these (plus optionally `last_axis`, `period`)."""

DEFAULT = "*"
"""Tolerance key that applies to every golden array without an entry of its own."""


def tolerance(atol: float, rtol: float, unit: str, reason: str, **extra) -> dict:
    """One tolerance entry (see the module docstring); `extra`: last_axis, period."""
    unknown = set(extra) - {"last_axis", "period"}
    if unknown:
        raise ValueError(f"unknown tolerance fields {sorted(unknown)}")
    entry = {"atol": float(atol), "rtol": float(rtol), "unit": unit, "reason": reason, **extra}
    check_tolerance(entry, "tolerance")
    return entry


def check_tolerance(entry: Mapping, key: str) -> None:
    """ValueError naming `key` unless the entry has finite atol, rtol >= 0 and a non-empty
    unit and reason."""
    missing = [k for k in TOLERANCE_KEYS if k not in entry]
    if missing:
        raise ValueError(f"tolerance {key!r} lacks {missing}")
    for k in ("atol", "rtol"):
        v = entry[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 <= v < np.inf):
            raise ValueError(f"tolerance {key!r}: {k} must be a finite number >= 0, got {v!r}")
    for k in ("unit", "reason"):
        if not isinstance(entry[k], str) or not entry[k].strip():
            raise ValueError(f"tolerance {key!r}: {k} must be a non-empty string")


def _entries(tolerances: Mapping, names: Sequence[str]) -> list[tuple[str, str, Mapping]]:
    """(key, array name, entry) for every compared array or part, in key order, `*`
    expanded over the golden arrays `names` that have no entry of their own."""
    out = []
    own = set()
    for key, entry in tolerances.items():
        if key == DEFAULT:
            continue
        check_tolerance(entry, key)
        name = key.split(":", 1)[0]
        own.add(name)
        out.append((key, name, entry))
    if DEFAULT in tolerances:
        check_tolerance(tolerances[DEFAULT], DEFAULT)
        out += [(n, n, tolerances[DEFAULT]) for n in names if n not in own]
    return out


def _where(index: tuple[int, ...], info: Mapping | None) -> str:
    """'index (7, 2, 4) (step 7, car 2 (cornering), field 4 (vy_mps))': the axis names and
    entry labels of the sidecar's array entry, where it gives them."""
    text = f"index {index}"
    axes = (info or {}).get("axes")
    if not axes or len(axes) != len(index):
        return text
    labels = (info or {}).get("labels") or {}
    parts = []
    for axis, i in zip(axes, index, strict=True):
        names = labels.get(axis)
        parts.append(f"{axis} {i}" + (f" ({names[i]})" if names and i < len(names) else ""))
    return f"{text} ({', '.join(parts)})"


def _is_exact(entry: Mapping, *arrays: np.ndarray) -> bool:
    """Equality is asked for (atol = rtol = 0, no period) or the arrays are not numbers."""
    approximate = entry["atol"] > 0 or entry["rtol"] > 0 or entry.get("period")
    return not (approximate and all(a.dtype.kind in "fiuc" for a in arrays))


def _bad(expected: np.ndarray, actual: np.ndarray, entry: Mapping):
    """(bad mask, |diff| or None, allowed or None) of two same-shape arrays."""
    if _is_exact(entry, expected, actual):
        if expected.dtype.kind in "fc" or actual.dtype.kind in "fc":
            e, a = expected.astype(np.float64), actual.astype(np.float64)
            return ~((e == a) | (np.isnan(e) & np.isnan(a))), None, None
        return ~(expected == actual), None, None
    e, a = expected.astype(np.float64), actual.astype(np.float64)
    e_nan, a_nan = np.isnan(e), np.isnan(a)
    with np.errstate(invalid="ignore"):
        diff = np.abs(a - e)
        if entry.get("period"):
            p = float(entry["period"])
            diff = np.abs(np.mod(a - e + 0.5 * p, p) - 0.5 * p)
    infinite = np.isinf(e) | np.isinf(a)
    diff = np.where(e_nan | a_nan, 0.0, np.where(infinite, np.where(e == a, 0.0, np.inf), diff))
    allowed = entry["atol"] + entry["rtol"] * np.abs(np.where(np.isfinite(e), e, 0.0))
    bad = (e_nan != a_nan) | ~(diff <= allowed)
    return bad, diff, allowed


def _rule(entry: Mapping, exact: bool) -> str:
    if exact:
        return f"must be equal, {entry['unit']}"
    rule = f"|diff| <= {entry['atol']:g} + {entry['rtol']:g} |golden| {entry['unit']}"
    return rule + (f", modulo {entry['period']:g}" if entry.get("period") else "")


def _compare_one(
    key: str, e: np.ndarray, a: np.ndarray, entry: Mapping, info: Mapping | None
) -> str | None:
    """The report line of one entry (None if it passes)."""
    last = entry.get("last_axis")
    if last is not None:
        idx = np.asarray(last, dtype=np.int64)
        e, a = e[..., idx], a[..., idx]
    bad, diff, allowed = _bad(e, a, entry)
    if not bad.any():
        return None

    def full(i) -> tuple[int, ...]:  # index into the whole array (parts select channels)
        i = tuple(int(x) for x in i)
        return i[:-1] + (int(idx[i[-1]]),) if last is not None else i

    first = tuple(int(i) for i in np.argwhere(bad)[0])
    msg = (
        f"{key}: {int(bad.sum())} of {bad.size} values out of tolerance "
        f"({_rule(entry, diff is None)}); "
        f"first at {_where(full(first), info)}: got {a[first]!r}, golden {e[first]!r}"
    )
    if diff is not None:
        msg += f" (|diff| {diff[first]:.3g} > {allowed[first]:.3g})"
        score = np.where(bad, diff / np.maximum(allowed, 1e-300), 0.0)
        worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(score)), bad.shape))
        msg += f"; worst at {_where(full(worst), info)}: |diff| {diff[worst]:.3g}"
    return msg


def compare(
    expected: Mapping[str, np.ndarray],
    actual: Mapping[str, np.ndarray],
    tolerances: Mapping[str, Mapping],
    label: str,
    arrays: Mapping[str, Mapping] | None = None,
) -> str | None:
    """None if every array that `tolerances` names agrees, else one line per failing entry,
    each starting with `label` (the golden file) and naming array, count, tolerance, the
    first and the worst index.

    Args:
        expected: the golden arrays by name (a golden file's .npz).
        actual: the arrays to check (from the current code, or a port's .npz).
        tolerances: the sidecar's `tolerances` (see the module docstring).
        label: names the golden file in every line of the report.
        arrays: the sidecar's `arrays` (axis names and labels for the report), optional.
    """
    arrays = arrays or {}
    lines = []
    covered: dict[str, set[int]] = {}
    for key, name, entry in _entries(tolerances, list(expected)):
        if name not in expected:
            lines.append(f"{key}: no golden array {name!r}")
            continue
        e = np.asarray(expected[name])
        if name not in actual:
            lines.append(f"{key}: missing (golden {e.dtype}{list(e.shape)})")
            continue
        a = np.asarray(actual[name])
        if a.shape != e.shape:
            lines.append(f"{key}: shape {list(a.shape)}, golden {list(e.shape)}")
            continue
        if entry.get("last_axis") is not None:
            part = {int(i) for i in entry["last_axis"]}
            overlap = covered.setdefault(name, set()) & part
            if overlap:
                lines.append(f"{key}: last-axis entries {sorted(overlap)} have two tolerances")
            covered[name] |= part
        lines.append(_compare_one(key, e, a, entry, arrays.get(name)))
    for name, seen in covered.items():
        rest = sorted(set(range(np.asarray(expected[name]).shape[-1])) - seen)
        if rest:
            lines.append(f"{name}: last-axis entries {rest} have no tolerance")
    lines = [f"{label}: {line}" for line in lines if line]
    return "\n".join(lines) or None


def assert_match(expected, actual, tolerances, label, arrays=None) -> None:
    """`compare`, raising AssertionError with its report on a mismatch."""
    report = compare(expected, actual, tolerances, label, arrays)
    if report is not None:
        raise AssertionError(report)


def identical(a: np.ndarray, b: np.ndarray) -> bool:
    """True if two arrays have the same dtype, shape and values (NaN where NaN): the test
    that a regenerated golden array is the committed one."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind in "fc":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))
