"""The paper's experiments as data: one `Experiment` per table, in the paper's vocabulary.

An experiment is rows (the table's models: a method, its offline data, extra flags), tasks
(held-out track and surface, each standing for one of the paper's tasks), seeds and a run
preset. Data names the paper's splits: target-simulator (AC's role) datasets of a training
split ('1T' ... '12T') and ODE datasets of splits ('Test': the held-out tracks, Sec. 4.2).
Built-in tasks use the built-in splits (pia.track.BUILTIN_SPLITS: the oval for IND, redwood
for RBR, sequoia for SIL); 'paper' tasks use the real circuits by paper code and need
$PIA_TRACKS_DIR (pia.track.SPLITS). A row that needs code that does not exist yet carries
`unavailable` (the reason), and a plan that includes it stops before any work.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from pia.experiments.methods import METHODS
from pia.track import MIN_EPISODE_S


@dataclass(frozen=True)
class Data:
    """The offline buffer of a row, by split names."""

    sim: str = "6T"
    """Training split (or '+'-joined splits or track names) with target-simulator datasets
    ('' for none; the paper: 6T, Sec. 4.2)."""
    ode: str = "Test"
    """'+'-joined splits or track names with ODE datasets ('' for none; 'Test': the held-out
    tracks)."""
    ode_fraction: float = 1.0
    """Share of each ODE dataset's episodes in the buffer (Appendix F.7)."""
    ode_dynamics: str = "ode"
    """'ode' or 'ode_simplified' (Appendix F.9)."""
    ode_flags: tuple[str, ...] = ()
    """Extra `build-buffer` flags of its ODE datasets, e.g. the grip family
    ('--buffer.ode_grip_range', '0.8', '1.05') or an identified car ('--buffer.ode_params',
    FILE): other datasets than the nominal ODE's, generated once for every row using them."""
    ode_tag: str = ""
    """Readable suffix of those datasets' folder names ('grip', 'sysid')."""


@dataclass(frozen=True)
class Row:
    """One model of a table."""

    label: str
    """Our row name (the paper's, where it has one)."""
    method: str
    """A key of pia.experiments.methods.METHODS."""
    data: Data = field(default_factory=Data)
    flags: tuple[str, ...] = ()
    """Extra `cli.py run` flags (ablations: '--agent.uncertainty', 'none')."""
    paper: tuple[str, str] = ("", "")
    """(table, model) of the paper's values for this row in reference/paper_results.csv."""
    unavailable: str = ""
    """Why this row cannot run yet ('' when it can)."""


@dataclass(frozen=True)
class Task:
    """A held-out finetuning task."""

    track: str
    surface: str = "optimal"
    paper: str = ""
    """The paper's task it stands for ('IND', 'SIL green'), the key of its reference values."""
    family: str = "builtin"
    """'builtin' (built-in splits) or 'paper' (real circuits; needs $PIA_TRACKS_DIR)."""
    min_episode_s: float = 0.0
    """Shortest finetuning episode that lets a lap be timed here: a preset with a shorter
    cap gets `--finetune.max_episode_steps` raised to it (0: the preset's cap). See
    pia.track.MIN_EPISODE_S."""

    @property
    def name(self) -> str:
        return self.track if self.surface == "optimal" else f"{self.track}-{self.surface}"


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    """What it reproduces, with the paper's table numbers."""
    rows: tuple[Row, ...]
    tasks: tuple[Task, ...]
    seeds: int = 3
    """Seeds per cell (the paper: mean of 3 seeds)."""
    preset: str = "paper"
    """Run preset of every cell (pia.pipeline.config.presets); --preset overrides it."""
    flags: tuple[str, ...] = ()
    """Flags of every cell (datasets' cells get the --buffer.* and --agent.* ones)."""
    summaries: tuple[tuple[str, str], ...] = ()
    """(paper table, metric key) of task-by-method summary tables (Tables 1, 2)."""


def _row(method: str, table: str = "Table 7", **kw) -> Row:
    m = METHODS[method]
    data = {"sim+ode": Data(), "sim": Data(ode=""), "ode": Data(sim=""),
            "none": Data(sim="", ode="")}[m.data]  # fmt: skip
    return Row(m.label, method, kw.pop("data", data), paper=(table, kw.pop("model", m.label)), **kw)


def _builtin(track: str, surface: str = "optimal", paper: str = "") -> Task:
    return Task(track, surface, paper, min_episode_s=MIN_EPISODE_S.get(track, 0.0))


_BUILTIN = (_builtin("oval", paper="IND"), _builtin("redwood", paper="RBR"),
            _builtin("sequoia", paper="SIL"))  # fmt: skip
_PAPER = tuple(Task(c, paper=c, family="paper") for c in ("IND", "RBR", "SIL"))
_SIL = _builtin("sequoia", paper="SIL")
_MAIN = tuple(_row(m) for m in ("iql", "sac", "fowm", "pia-ac", "pia"))
_SUMMARIES = (("Table 1", "best_lap_s"), ("Table 2", "miles_per_failure"))
GRIP_FAMILY = ("0.8", "1.05")
"""The grip family's range: covers Appendix B.2's dusty (0.86) and green (0.94) surfaces and
a little above nominal (reference/sysid.md)."""
IDENTIFIED_CAR = "reference/sysid_f3_identified.json"
"""The car `cli.py sysid fit` identified from target telemetry (reference/sysid.md);
relative to the repository root, where `cli.py` runs."""


def _scaling() -> Experiment:
    rows = tuple(
        replace(_row("pia-ac", "Table 8", model=f"{n} tracks"), label=f"{n} tracks",
                data=Data(sim=f"{n}T", ode=""))
        for n in (1, 3, 6, 9, 12)
    )  # fmt: skip
    return Experiment("scaling", "Table 8 (F.2): PIA-MBRL-AC with 1-12 training tracks",
                      rows, _BUILTIN)  # fmt: skip


def _fraction() -> Experiment:
    rows = [replace(_row("pia-ac", "Table 12", model="0% ODE"), label="0% ODE")]
    for pct in (25, 50, 75, 100):
        row = _row("pia", "Table 12", model=f"{pct}% ODE", data=Data(ode_fraction=pct / 100))
        rows.append(replace(row, label=f"{pct}% ODE"))
    return Experiment("fraction", "Table 12 (F.7): share of the ODE data, AC data fixed",
                      tuple(rows), (_SIL,))  # fmt: skip


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment("rq1", "Tables 1, 2, 7 (F.1): methods on the held-out tracks",
                   _MAIN, _BUILTIN + _PAPER, summaries=_SUMMARIES),
        Experiment("surfaces", "Table 2 / Table 7 (F.1): green and dusty surfaces",
                   tuple(_row(m) for m in ("fowm", "pia-ac", "pia")),
                   (_builtin("sequoia", "green", "SIL green"),
                    _builtin("sequoia", "dusty", "SIL dusty")),
                   summaries=_SUMMARIES),
        _scaling(),
        Experiment("synthetic", "Table 9 (F.3): synthetic-only pretraining", (
            Row("SCRATCH", "tdmpc2-scratch", Data(sim="", ode=""),
                paper=("Table 9", "SCRATCH")),
            Row("ODE ONLY", "pia", Data(sim="", ode="9T+Test"), paper=("Table 9", "ODE ONLY")),
            replace(_row("pia-ac", "Table 9", model="AC ONLY"), label="AC ONLY"),
            Row("LOW AC", "pia", Data(sim="1T"), paper=("Table 9", "LOW AC")),
            replace(_row("pia", "Table 9", model="LOW ODE"), label="LOW ODE"),
        ), (_SIL,
            # beyond the paper's Table 9 (Silverstone only): the oval, where pretrained
            # agents lap at CPU scale (rq1), so SCRATCH has something to be compared with
            _builtin("oval", paper="IND"))),
        Experiment("ablations", "Table 10 (F.4, F.5): ODE signal, sub-task id, uncertainty", (
            replace(_row("pia-ac", "Table 10", model="No ODE (AC)"), label="No ODE (AC)"),
            replace(_row("pia", "Table 10", model="ODE G only"), label="ODE G only",
                    flags=("--buffer.ode_signal", "geometry")),
            replace(_row("pia", "Table 10", model="ODE D only"), label="ODE D only",
                    flags=("--buffer.ode_signal", "dynamics")),
            replace(_row("pia", "Table 10", model="ODE G+D"), label="ODE G+D"),
            replace(_row("pia", "Table 10", model="W/o sub-task id"), label="W/o sub-task id",
                    flags=("--agent.task_conditioning", "none")),
            replace(_row("pia", "Table 10", model="W/o uncertainty"), label="W/o uncertainty",
                    flags=("--agent.uncertainty", "none")),
        ), (_SIL,)),
        _fraction(),
        Experiment("simplified", "Table 14 (F.9): simplified ODE", (
            _row("pia-ac", "Table 14"),
            replace(_row("pia", "Table 14", model="Simplified ODE"), label="Simplified ODE",
                    data=Data(ode_dynamics="ode_simplified")),
            _row("pia", "Table 14"),
        ), (_SIL,)),
        Experiment("sac-ode", "Table 13 (F.8): SAC scratch vs SAC + 50k ODE warm-start", (
            _row("sac", "Table 13"),
            _row("sac-ode", "Table 13"),
        ), (_SIL,)),
        Experiment("grip", "issue 19 (beyond the paper): a grip-parameterised ODE family and "
                   "the identified ODE on the surfaces the nominal ODE does not cover", (
            _row("pia-ac", "Table 7"),
            _row("pia", "Table 7"),
            Row("ODE grip family", "pia",
                Data(ode_flags=("--buffer.ode_grip_range", *GRIP_FAMILY), ode_tag="grip"),
                paper=("Table 7", "PIA-MBRL-ODE")),
            Row("ODE identified", "pia",
                Data(ode_flags=("--buffer.ode_params", IDENTIFIED_CAR), ode_tag="sysid"),
                paper=("Table 7", "PIA-MBRL-ODE")),
        ), (_builtin("sequoia", "dusty", "SIL dusty"), _builtin("sequoia", "green", "SIL green"),
            _SIL,
            # the oval: the only built-in track where agents lap at CPU scale (rq1), so the
            # only one where the optimal -> dusty / green lap-time loss can be measured
            _builtin("oval", paper="IND"), _builtin("oval", "dusty", "IND dusty"),
            _builtin("oval", "green", "IND green"))),
        Experiment("tiny", "test experiment: PIA-MBRL-ODE on redwood, smoke preset, smaller",
                   (_row("pia", data=Data(sim="1T", ode="redwood")),),
                   (Task("redwood", paper="RBR"),), seeds=2, preset="smoke",
                   flags=("--buffer.episodes", "1", "--buffer.num_envs", "1",
                          "--pretrain.steps", "4", "--pretrain.checkpoint_every", "2",
                          "--finetune.episodes", "2", "--finetune.max_episode_steps", "30",
                          "--finetune.updates_per_step", "0.05")),
    )
}  # fmt: skip
"""Every experiment `cli.py experiment NAME` runs."""
