"""`cli.py report`: the Appendix E table (markdown + CSV, the paper's Table 7 layout: one row
per method the run directory holds, in Table 7's order, then a random policy's and the
reference driver's) and plots from a run directory. Plots need the optional matplotlib
extra; tables never do."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from pia.pipeline.rundir import RunDir, write_json_atomic

COLUMNS = (
    ("Model", None),
    ("Best Lap (s) ↓", "best_lap_s"),
    ("Best Reward ↑", "best_reward"),
    ("# Ep to 1st Success ↓", "episodes_to_first_success"),
    ("# Failures ↓", "failures"),
    ("# Crashes ↓", "crashes"),
    ("# Low Speed ↓", "low_speed"),
    ("Miles per Failure ↑", "miles_per_failure"),
)
"""The columns of the paper's result tables (Tables 7-14), in order."""


def _cell(key: str, value: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "Fail" if key == "best_lap_s" else "–"
    if key in ("failures", "crashes", "low_speed", "episodes_to_first_success"):
        return f"{value:g}"
    return f"{value:.2f}"


OFFLINE_COLUMNS = ("best_lap_s", "best_reward")
"""What Table 7 reports for IQL, evaluated offline: its other cells are '–' (no online
episodes to count); RUN/report/methods.json keeps every metric of its episodes."""


def table_rows(model: str, metrics: dict, offline: bool = False) -> list[str]:
    keys = [k for _, k in COLUMNS[1:]]
    return [model] + [
        _cell(k, metrics.get(k)) if not offline or k in OFFLINE_COLUMNS else "–" for k in keys
    ]


def write_tables(out: Path, rows: list[list[str]], notes: list[str] = ()) -> tuple[Path, Path]:
    """appendix_e.md (the table, then `notes` as lines below it) and appendix_e.csv."""
    out.mkdir(parents=True, exist_ok=True)
    header = [c for c, _ in COLUMNS]
    md = out / "appendix_e.md"
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += [""] + [f"Note: {n}" for n in notes] if notes else []
    md.write_text("\n".join(lines) + "\n")
    path_csv = out / "appendix_e.csv"
    with open(path_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return md, path_csv


def plot_run(run: RunDir, curves: dict[str, list[dict]], out: Path, track_name: str) -> list[Path]:
    """Learning curves per episode (one line per method of `curves`, {label: episode
    summaries}), failure locations on the track map (Fig. 3a) and pretraining losses of the
    first method. Returns the written files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pia.track import load_track

    written = []
    first_label, summaries = next(iter(curves.items()))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    all_laps = []
    for label, rows in curves.items():
        eps = [s["episode"] + 1 for s in rows]
        axes[0].plot(eps, [s.get("episode_return", math.nan) for s in rows], "o-", label=label)
        laps = [s.get("best_lap_s") for s in rows]
        laps = [math.nan if v is None else float(v) for v in laps]
        all_laps += laps
        axes[1].plot(eps, laps, "o-", label=label)
        fails = [int(s.get("reason") in ("crash", "low_speed")) for s in rows]
        axes[2].step(eps, [sum(fails[: i + 1]) for i in range(len(fails))], where="post",
                     label=label)  # fmt: skip
        first = next((s["episode"] + 1 for s in rows if s.get("lap_count", 0) > 0), None)
        if first is not None:
            axes[2].axvline(first, color=axes[2].lines[-1].get_color(), ls="--",
                            label=f"{label}: first success, episode {first}")  # fmt: skip
    axes[0].set(xlabel="episode", ylabel="episode return", title="reward per episode")
    axes[0].legend(loc="best", fontsize=7)
    if all(math.isnan(v) for v in all_laps):
        axes[1].text(0.5, 0.5, "no completed lap yet", ha="center", va="center",
                     transform=axes[1].transAxes)  # fmt: skip
        axes[1].set_yticks([])
    axes[1].set(xlabel="episode", ylabel="best lap in episode (s)", title="lap time")
    for ax in axes:
        ax.xaxis.get_major_locator().set_params(integer=True)
    axes[2].legend(loc="upper left", fontsize=7)
    axes[2].set(xlabel="episode", ylabel="cumulative failures", title="failures")
    axes[2].yaxis.get_major_locator().set_params(integer=True)
    fig.tight_layout()
    path = out / "learning_curves.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    track = load_track(track_name)
    fig, ax = plt.subplots(figsize=(6, 6))
    for border in (track.left_border_xy, track.right_border_xy):
        ax.plot(border[:, 0], border[:, 1], "k-", lw=0.8)
    ax.plot(track.raceline.xy[:, 0], track.raceline.xy[:, 1], "b-", lw=0.5, alpha=0.5)
    ax.plot(*track.start_xy, "gs", label="start")
    for reason, marker in (("crash", "rx"), ("low_speed", "mo")):
        pts = [(s["end_x_m"], s["end_y_m"]) for s in summaries if s.get("reason") == reason]
        if pts:
            xs, ys = zip(*pts, strict=True)
            ax.plot(xs, ys, marker, ms=9, mew=2, label=f"{reason} ({len(pts)})")
    ax.set_aspect("equal")
    ax.set_title(f"{first_label}: failure locations on {track_name} (Fig. 3a)", fontsize=9)
    ax.legend(loc="best", fontsize=8)
    path = out / "failure_locations.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    method = run.method
    pre = [m for m in run.read_metrics()
           if m.get("stage") == "pretrain" and m.get("method", "pia") == method]  # fmt: skip
    if pre:
        keys = [k for k in pre[-1] if "/" in k and not k.startswith("probe/")][:6]
        fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3))
        for ax, key in zip(list(axes) if len(keys) > 1 else [axes], keys, strict=True):
            ax.plot([m["step"] for m in pre], [m.get(key, math.nan) for m in pre])
            ax.set(title=key, xlabel="update")
        fig.tight_layout()
        path = out / "pretrain_losses.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def no_lap_note(track: str, max_episode_steps: int) -> str:
    """What a report says when the reference driver times no lap in the episode cap: the
    best lap and the first success cannot be measured on this task, for any method."""
    from pia.dynamics.protocol import CONTROL_DT_S

    return (f"the reference driver times no lap of {track} within the finetuning episode cap "
            f"({max_episode_steps} steps = {max_episode_steps * CONTROL_DT_S:g} s), so no "
            "method's best lap or first success can be measured here; raise "
            "--finetune.max_episode_steps above its lap from rest (`cli.py drive --track "
            f"{track} --dynamics target --laps 1`)")  # fmt: skip


def report(run: RunDir, plots: bool = True, baselines: bool = True) -> dict:
    """Write RUN/report/: appendix_e.md/.csv (one row per method with episodes here, in Table
    7's order, then a random policy's and the reference driver's on the same task),
    methods.json (every metric of every row) and (with matplotlib) the plots."""
    from pia.env.metrics import episode_metrics
    from pia.pipeline.methods import LABELS, stage_c_episodes

    cfg = run.load_config()
    held = {m: stage_c_episodes(run, m) for m in LABELS}
    held = {m: eps for m, eps in held.items() if eps}
    if not held:
        raise FileNotFoundError(
            f"no finetuning (or IQL evaluation) episodes in {run.root}: run finetune first"
        )
    from pia.pipeline.baselines import baseline_summaries

    task = f"{cfg.name}, {cfg.finetune.track}, {cfg.finetune.surface}"
    rows, table = [], {}
    for method, eps in held.items():
        label = f"{LABELS[method]} ({task})"
        table[label] = {"method": method, **episode_metrics(eps)}
        rows.append(table_rows(label, table[label], offline=method == "iql"))
    notes = []
    if baselines:
        for name, eps in baseline_summaries(run, cfg).items():
            label = f"{name} (same task)"
            table[label] = episode_metrics(eps)
            rows.append(table_rows(label, table[label]))
            if name == "reference driver" and not table[label]["laps"]:
                notes.append(no_lap_note(cfg.finetune.track, cfg.finetune.max_episode_steps))
    md, path_csv = write_tables(run.report, rows, notes)
    write_json_atomic(run.report / "methods.json", table)
    files = [md, path_csv, run.report / "methods.json"]
    # the plots follow the main method (PIA-MBRL-ODE when present; IQL's episodes are an
    # evaluation, not a learning curve, so it comes last)
    order = [m for m in ("pia", "pia-ac", "fowm", "sac", "sac-ode", "tdmpc2-scratch", "iql")
             if m in held]  # fmt: skip
    if plots:
        curves = {LABELS[m]: held[m] for m in order if m != "iql" or len(order) == 1}
        try:
            files += plot_run(run.for_method(order[0]), curves, run.report, cfg.finetune.track)
        except ImportError:
            print("matplotlib is not installed: tables only (pip install 'pia[plot]')")
    main = table[f"{LABELS[order[0]]} ({task})"]
    return {"metrics": main, "rows": table, "files": [str(p) for p in files], "notes": notes}
