"""Which of the paper's orderings hold here: PIA-MBRL-ODE against every other row, per task
and metric, as a probability of improvement with a 95 % stratified-bootstrap interval.

The paper's claim is an ordering (PIA-MBRL-ODE laps faster and fails less than PIA-MBRL-AC,
FOWM, IQL and SAC: Tables 1, 2, 7; each ablation does worse than the full model: Table 10).
For one task, rows X (PIA-MBRL-ODE, n seeds) and Y (another row, m seeds):

    P(X > Y) = 1 / (n m) * sum_ij ( [x_i better than y_j] + 0.5 [x_i ties y_j] )

(rliable's probability of improvement, the Mann-Whitney U statistic divided by n m). It
needs no lap time for a run that never laps: a 'Fail' (NaN best lap, NaN episodes to first
success) ranks below every finite value and ties another Fail. The interval resamples each
row's seeds with replacement, independently (stratified by row), 2,000 times; over all
tasks it is the mean of the per-task P, resampled within each task.

Verdict per (task, metric, row): the paper's direction (from its two values for the task;
'tie' or 'n/a' when they are equal or missing), and ours: 'holds' when the interval lies
above 0.5 (PIA-MBRL-ODE better) and the paper says better, 'reversed' when it lies below 0.5,
'not resolved' when it contains 0.5. With 3 seeds per row the percentile bootstrap is narrow
when all 9 pairs agree (then the interval is [1, 1]): it describes these seeds, it is not a
significance test.

    ROOT/tables/<experiment>/orderings.csv   one line per (task, metric, row)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pia.experiments.definitions import Data, Row
from pia.experiments.paper import paper_value
from pia.pipeline.report import COLUMNS

LOWER_IS_BETTER = {key: title.endswith("↓") for title, key in COLUMNS[1:]}
"""The paper's seven columns (Appendix E) and their direction, from the arrows of the
table headers (pia.pipeline.report.COLUMNS)."""

ORDERED_METRICS = ("best_lap_s", "miles_per_failure", "failures", "episodes_to_first_success")
"""The metrics the paper's claim is about: speed (Table 1), safety (Table 2), failures and
sample efficiency (Table 7)."""


def reference_row(rows: Sequence[Row]) -> Row | None:
    """PIA-MBRL-ODE as the paper runs it: method 'pia' on the default data, no extra flags
    (rq1's 'PIA-MBRL-ODE', Table 10's 'ODE G+D'); None if the experiment has none."""
    return next((r for r in rows if r.method == "pia" and r.data == Data() and not r.flags), None)


def _scores(values: np.ndarray, lower_is_better: bool) -> np.ndarray:
    """Values as 'higher is better' scores, a Fail (NaN) below everything."""
    v = np.asarray(values, float)
    s = -v if lower_is_better else v
    return np.where(np.isnan(s), -np.inf, s)


def _better(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[a > b] + 0.5 [a == b] over the last two axes' pairs: (..., n), (..., m) -> (..., n, m)
    (-inf == -inf: two Fails tie)."""
    x, y = a[..., :, None], b[..., None, :]
    return (x > y) + 0.5 * (x == y)


def p_improvement(x: np.ndarray, y: np.ndarray, lower_is_better: bool) -> float:
    """P(a run of x is better than a run of y), ties counted half; NaN = Fail (worst)."""
    a, b = _scores(x, lower_is_better), _scores(y, lower_is_better)
    if a.size == 0 or b.size == 0:
        return math.nan
    return float(_better(a, b).mean())


def p_improvement_ci(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
    lower_is_better: bool,
    reps: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(P, low, high): the mean over tasks of P(x > y) for `pairs` [(x, y) per task], with
    the percentile interval of `reps` resamples of each row's seeds within each task."""
    pairs = [(np.asarray(x, float), np.asarray(y, float)) for x, y in pairs if len(x) and len(y)]
    if not pairs:
        return math.nan, math.nan, math.nan
    point = float(np.mean([p_improvement(x, y, lower_is_better) for x, y in pairs]))
    rng = np.random.default_rng(seed)
    stats = np.zeros(reps)
    for x, y in pairs:
        a, b = _scores(x, lower_is_better), _scores(y, lower_is_better)
        ra = a[rng.integers(0, a.size, size=(reps, a.size))]  # (reps, n)
        rb = b[rng.integers(0, b.size, size=(reps, b.size))]  # (reps, m)
        stats += _better(ra, rb).mean(axis=(1, 2))
    stats /= len(pairs)
    low, high = np.percentile(stats, [2.5, 97.5])
    return point, float(low), float(high)


def paper_direction(ours: str, theirs: str, lower_is_better: bool) -> str:
    """'better', 'worse', 'tie' (PIA-MBRL-ODE against the other row in the paper) or 'n/a'
    (a value missing or printed '–'). The paper's 'Fail' (no lap) ranks below every value."""

    def value(text: str) -> float:
        if text.strip().lower() == "fail":
            return -math.inf
        v = float(text)  # '–' raises: n/a
        return -v if lower_is_better else v

    if not ours or not theirs:
        return "n/a"
    try:
        a, b = value(ours), value(theirs)
    except ValueError:
        return "n/a"
    return "tie" if a == b else ("better" if a > b else "worse")


MIN_SEEDS = 3
"""Seeds each row needs on a task before a verdict is given (the project's bar for a
learning claim); below it the verdict says 'too few seeds'."""


def verdict(paper: str, low: float, high: float, seeds: int = MIN_SEEDS) -> str:
    """'holds' / 'reversed' / 'not resolved' of the paper's direction, from our interval;
    'tie (paper ...)' when every pair ties (e.g. both rows Fail on every seed), 'too few
    seeds' when a row has fewer than MIN_SEEDS (`seeds`: the smaller count). Paper '': no
    paper direction, ours alone ('better' / 'worse' / 'tie' / 'not resolved')."""
    if math.isnan(low):
        return "not run"
    if seeds < MIN_SEEDS:
        return "too few seeds"
    if low == high == 0.5:
        return f"tie (paper {paper})" if paper else "tie"
    ours = "better" if low > 0.5 else ("worse" if high < 0.5 else "")
    if not ours:
        return "not resolved"
    if not paper:
        return ours
    if paper in ("tie", "n/a"):
        return f"ours {ours} (paper {paper})"
    return "holds" if ours == paper else "reversed"


def orderings(plan, data: dict, reps: int = 2000) -> list[dict]:
    """One dict per (task or 'all tasks', metric, other row): PIA-MBRL-ODE against it.
    `data` is aggregate.collect's {(row, task): {seed: metrics}}."""
    ref = reference_row(plan.rows)
    if ref is None:
        return []
    out = []
    for key in ORDERED_METRICS:
        lower = LOWER_IS_BETTER[key]
        for other in (r for r in plan.rows if r.label != ref.label):
            pairs = []
            for task in plan.tasks:
                x = np.array([m[key] for m in data[(ref.label, task.name)].values()], float)
                y = np.array([m[key] for m in data[(other.label, task.name)].values()], float)
                pairs.append((x, y))
                p, lo, hi = p_improvement_ci([(x, y)], lower, reps=reps)
                direction = paper_direction(
                    paper_value(ref.paper[0], task.paper, ref.paper[1], key),
                    paper_value(other.paper[0], task.paper, other.paper[1], key),
                    lower,
                )
                why = verdict(direction, lo, hi, min(x.size, y.size))
                out.append({"task": task.name, "paper_task": task.paper, "metric": key,
                            "row": ref.label, "other": other.label, "seeds": len(x),
                            "other_seeds": len(y), "p_improvement": p, "ci_low": lo,
                            "ci_high": hi, "paper": direction,
                            "verdict": why})  # fmt: skip
            if len(plan.tasks) > 1:
                p, lo, hi = p_improvement_ci(pairs, lower, reps=reps)
                fewest = min(min(len(x), len(y)) for x, y in pairs)
                out.append({"task": "all tasks", "paper_task": "", "metric": key,
                            "row": ref.label, "other": other.label,
                            "seeds": sum(len(x) for x, _ in pairs),
                            "other_seeds": sum(len(y) for _, y in pairs), "p_improvement": p,
                            "ci_low": lo, "ci_high": hi, "paper": "",
                            "verdict": verdict("", lo, hi, fewest)})  # fmt: skip
    return out


def markdown(rows: list[dict]) -> list[str]:
    """The orderings as a markdown section (empty without a reference row)."""
    if not rows:
        return []
    ref = rows[0]["row"]
    lines = [f"## Orderings: {ref} against each row", "",
             f"P({ref} better) over pairs of seeds, [95 % stratified-bootstrap interval]; a "
             "Fail ranks below every value. Paper: its direction for the task "
             f"({ref} better / worse / tie). Verdict: 'holds' when the interval lies on the "
             "paper's side of 0.5, 'reversed' on the other, 'not resolved' when it contains "
             "0.5, 'tie' when every pair of seeds ties (e.g. no lap in either row); "
             f"'too few seeds' below {MIN_SEEDS} per row. With 3 seeds it describes these "
             "seeds; it is not a significance test.", "",
             "| task | metric | against | seeds | P(better) | paper | verdict |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        p = "–" if math.isnan(r["p_improvement"]) else (
            f"{r['p_improvement']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]")  # fmt: skip
        seeds = f"{r['seeds']} v {r['other_seeds']}"
        lines.append(f"| {r['task']} | {r['metric']} | {r['other']} | {seeds} | {p} | "
                     f"{r['paper'] or '–'} | {r['verdict']} |")  # fmt: skip
    return lines + [""]
