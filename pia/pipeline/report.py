"""`cli.py report`: the Appendix E table (markdown + CSV, the paper's layout) and plots
from a run directory. Plots need the optional matplotlib extra; tables never do."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from pia.pipeline.finetune import finetune_summaries
from pia.pipeline.rundir import RunDir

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


def table_rows(model: str, metrics: dict) -> list[str]:
    return [model] + [_cell(k, metrics.get(k)) for _, k in COLUMNS[1:]]


def write_tables(out: Path, rows: list[list[str]]) -> tuple[Path, Path]:
    out.mkdir(parents=True, exist_ok=True)
    header = [c for c, _ in COLUMNS]
    md = out / "appendix_e.md"
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    md.write_text("\n".join(lines) + "\n")
    path_csv = out / "appendix_e.csv"
    with open(path_csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return md, path_csv


def plot_run(run: RunDir, summaries: list[dict], out: Path, track_name: str) -> list[Path]:
    """Learning curves per episode, failure locations on the track map (Fig. 3a),
    pretraining losses. Returns the written files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pia.track import load_track

    written = []
    eps = [s["episode"] + 1 for s in summaries]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(eps, [s.get("episode_return", math.nan) for s in summaries], "o-")
    axes[0].set(xlabel="episode", ylabel="episode return", title="reward per episode")
    laps = [s.get("best_lap_s") for s in summaries]
    laps = [math.nan if v is None else float(v) for v in laps]
    axes[1].plot(eps, laps, "o-")
    if all(math.isnan(v) for v in laps):
        axes[1].text(0.5, 0.5, "no completed lap yet", ha="center", va="center",
                     transform=axes[1].transAxes)  # fmt: skip
        axes[1].set_xlim(0.5, len(eps) + 0.5)
        axes[1].set_yticks([])
    axes[1].set(xlabel="episode", ylabel="best lap in episode (s)", title="lap time")
    for ax in axes:
        ax.xaxis.get_major_locator().set_params(integer=True)
    fails = [int(s.get("reason") in ("crash", "low_speed")) for s in summaries]
    axes[2].step(eps, [sum(fails[: i + 1]) for i in range(len(fails))], where="post")
    first = next((s["episode"] + 1 for s in summaries if s.get("lap_count", 0) > 0), None)
    if first is not None:
        axes[2].axvline(first, color="g", ls="--", label=f"first success: episode {first}")
        axes[2].legend(loc="upper left")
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
    ax.set_title(f"failure locations on {track_name} (Fig. 3a)")
    ax.legend(loc="best", fontsize=8)
    path = out / "failure_locations.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    pre = [m for m in run.read_metrics() if m.get("stage") == "pretrain"]
    if pre:
        keys = [k for k in pre[-1] if k.startswith("train/")][:6]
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


def report(run: RunDir, plots: bool = True, baselines: bool = True) -> dict:
    """Write RUN/report/: appendix_e.md/.csv (the agent's row, then a random policy's and the
    reference driver's on the same task) and (with matplotlib) the plots."""
    from pia.env.metrics import episode_metrics

    cfg = run.load_config()
    summaries = finetune_summaries(run)
    if not summaries:
        raise FileNotFoundError(f"no finetuning episodes in {run.episodes}: run finetune first")
    from pia.pipeline.baselines import baseline_summaries

    metrics = episode_metrics(summaries)
    model = f"PIA-MBRL ({cfg.name}, {cfg.finetune.track}, {cfg.finetune.surface})"
    rows = [table_rows(model, metrics)]
    if baselines:
        for name, eps in baseline_summaries(run, cfg).items():
            rows.append(table_rows(f"{name} (same task)", episode_metrics(eps)))
    md, path_csv = write_tables(run.report, rows)
    files = [md, path_csv]
    if plots:
        try:
            files += plot_run(run, summaries, run.report, cfg.finetune.track)
        except ImportError:
            print("matplotlib is not installed: tables only (pip install 'pia[plot]')")
    return {"metrics": metrics, "files": [str(p) for p in files]}
