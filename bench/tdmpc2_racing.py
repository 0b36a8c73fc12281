"""Evidence: TD-MPC2 checkpoints of a run directory drive better than a random policy (issue 8).

Loads checkpoints of a pipeline run (`cli.py run ...`: e.g. `pretrained` and
`finetune-latest`) and drives each, without exploration noise, on `--cars` cars at once from
the same seeded starts (`--start line`: at rest on the start line, as finetuning starts;
`random`: seeded random points of the racing line at speed), beside a uniformly random
policy and the reference driver on the same starts. Reports per policy: mean and median
distance driven, full laps driven (distance >= track length before an incident), timed laps,
best lap, mean return, and how the episodes ended. Writes the table as JSON with `--out`.

    python bench/tdmpc2_racing.py --run-dir runs/ode-sac --start random --cars 8
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from pia.env.driver import ReferenceDriver, drive
from pia.env.vector import RacingVectorEnv
from pia.pipeline.buffer import track_vocab
from pia.pipeline.checks import optional_kind
from pia.pipeline.config import RunConfig
from pia.pipeline.finetune import task_ids
from pia.pipeline.reuse import PLANNING_ONLY
from pia.tdmpc2.config import TDMPC2Config


def planner_policy(
    path: Path, cfg: RunConfig, num_cars: int, policy_prior: bool = False,
    explore: bool = False, **planner,
):  # fmt: skip
    """policy(core) -> actions (N, 3): the checkpoint's MPPI planner (or its policy prior
    pi with `policy_prior`), one warm start per car, without exploration noise unless
    `explore` (the noise finetuning episodes are driven with). `planner`: TDMPC2Config
    fields to change for planning only (e.g. uncertainty, uncertainty_coef)."""
    from pia.tdmpc2 import agent

    state, tcfg = agent.load(path)
    tcfg = tcfg.replace(**planner) if planner else tcfg
    track_id, source_id = task_ids(cfg)
    track_ids, source_ids = [track_id] * num_cars, [source_id] * num_cars
    box = {"state": state, "mean": agent.initial_mean(tcfg, num_cars, 3), "first": True}

    def policy(core) -> np.ndarray:
        obs = core.state.obs.astype(np.float32)
        if policy_prior:
            box["state"], action = agent.act_policy(
                box["state"], tcfg, obs, track_ids, source_ids, explore=explore
            )
            return np.asarray(action, np.float64)
        first = np.full(num_cars, box["first"])
        box["state"], out = agent.act(
            box["state"], tcfg, obs, track_ids, source_ids, box["mean"], first, explore=explore
        )
        box["mean"], box["first"] = np.asarray(out.mean), False
        return np.asarray(out.action, np.float64)

    return policy


def random_policy(seed: int):
    rng = np.random.default_rng(seed)
    return lambda core: rng.uniform(-1.0, 1.0, (core.num_cars, 3))


def driver_policy(core):
    driver = ReferenceDriver(core.track)
    return driver.act


def summarise(infos: list[dict], length_m: float) -> dict:
    dist = np.array([i["distance_m"] for i in infos])
    best = [i["best_lap_s"] for i in infos if i["best_lap_s"] is not None]
    reasons: dict[str, int] = {}
    for i in infos:
        reasons[i["reason"]] = reasons.get(i["reason"], 0) + 1
    return {
        "distance_mean_m": float(dist.mean()),
        "distance_median_m": float(np.median(dist)),
        "full_laps_driven": int(np.sum(dist >= length_m)),
        "timed_laps": int(sum(i["lap_count"] for i in infos)),
        "best_lap_s": min(best) if best else None,
        "return_mean": float(np.mean([i["episode_return"] for i in infos])),
        "reasons": reasons,
    }


PLAN_FIELDS = tuple(f for f in PLANNING_ONLY if f not in ("prior_mean", "uncertainty")) + (
    "horizon",
)
"""The numeric fields `--plan` may set: the planning-only ones (pia.pipeline.reuse; the
bool and the penalty form have their own flags) and the horizon, which only this
evaluation changes (training used the checkpoint's)."""


def _plan_field(item: str) -> tuple[str, int | float]:
    """'temperature=0.05' -> ('temperature', 0.05), typed as TDMPC2Config types the field (an
    int field's value must be an integer); a field outside PLAN_FIELDS, a missing '=' or a
    value of the wrong kind stops with the item named."""
    key, sep, raw = item.partition("=")
    if not sep or key not in PLAN_FIELDS:
        raise SystemExit(f"--plan {item!r}: expected FIELD=VALUE with FIELD in {PLAN_FIELDS}")
    types = {f.name: str(f.type) for f in dataclasses.fields(TDMPC2Config)}
    kind = optional_kind(types[key])[0]  # as the CLI's flags read an annotation
    try:
        value: int | float = int(raw) if kind == "int" else float(raw)
    except ValueError:
        wanted = "an integer" if kind == "int" else "a number"
        raise SystemExit(f"--plan {item!r}: {raw!r} is not {wanted}") from None
    if not np.isfinite(value):
        raise SystemExit(f"--plan {item!r}: not finite")
    return key, value


def planning_changes(args: argparse.Namespace) -> dict:
    """The TDMPC2Config fields the MPPI rows plan with instead of the checkpoint's, from the
    flags that set them (None: unchanged). `--plan-without-termination` plans with
    `episodic` off: a trained termination head stays in the weights but no predicted
    termination ends a trajectory (pia.tdmpc2.planner.estimate_value), which separates what
    the head does to planning from what training with it did to the rest of the model."""
    return {
        k: v
        for k, v in (
            ("uncertainty", args.uncertainty),
            ("uncertainty_coef", args.uncertainty_coef),
            ("max_std", args.max_std),
            ("prior_mean", args.prior_mean),
            ("episodic", False if args.plan_without_termination else None),
        )
        if v is not None
    }


def with_dynamics(cfg: RunConfig, name: str) -> RunConfig:
    """`cfg` driving its finetuning task in dynamics `name` (`--dynamics`); the task vector's
    source follows (pia.pipeline.finetune.source_name). An unknown name is the config's own
    error (its choices), as a SystemExit naming the flag."""
    try:
        finetune = dataclasses.replace(cfg.finetune, dynamics=name)
    except ValueError as err:
        raise SystemExit(f"--dynamics {name!r}: {err}") from None
    return dataclasses.replace(cfg, finetune=finetune)


def with_track(cfg: RunConfig, name: str) -> RunConfig:
    """`cfg` driving track `name` instead of its finetuning track (`--track`: e.g. one of its
    training tracks, to judge a checkpoint where the method may look). The agent's track
    slots come from the config's tracks, the finetuning one included, so a move that would
    change them (a track outside the run's, or a finetuning track no dataset shares) is
    refused as a SystemExit naming the flag and the run's tracks."""
    moved = dataclasses.replace(cfg, finetune=dataclasses.replace(cfg.finetune, track=name))
    vocab = track_vocab(cfg)
    if track_vocab(moved) != vocab:
        raise SystemExit(
            f"--track {name!r}: the agent's track slots would change ({vocab} -> "
            f"{track_vocab(moved)}); drive a track of the run's datasets, with the finetuning "
            "track in them too"
        )
    return moved


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--run-dir", required=True)
    p.add_argument("--checkpoints", nargs="*", default=["pretrained", "finetune-latest"])
    p.add_argument(
        "--snapshots", action="store_true",
        help="drive every pretrain-step-NNNNNN checkpoint of the run (`--keep-every`), in "
        "step order, before --checkpoints",
    )  # fmt: skip
    p.add_argument(
        "--dynamics", default=None,
        help="drive in these dynamics instead of the run's finetuning ones (e.g. ode: the "
        "cheap simulator of the offline data; the agent is told that source)",
    )  # fmt: skip
    p.add_argument(
        "--track", default=None,
        help="drive this track of the run (e.g. a training track) instead of its finetuning one",
    )  # fmt: skip
    p.add_argument("--cars", type=int, default=8)
    p.add_argument("--start", default="line", help="line | random")
    p.add_argument("--max-steps", type=int, default=1500)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--policy-prior", action="store_true", help="also drive pi directly")
    p.add_argument("--out", default=None, help="write the table as JSON here")
    p.add_argument("--uncertainty", default=None, help="plan with this penalty form instead")
    p.add_argument("--uncertainty-coef", type=float, default=None, help="and coefficient")
    p.add_argument("--max-std", type=float, default=None, help="plan with this MPPI max std")
    p.add_argument("--explore", action="store_true",
                   help="drive with the exploration noise of finetuning episodes")  # fmt: skip
    p.add_argument(
        "--prior-mean", action="store_true", default=None,
        help="plan from the policy prior's trajectory (TDMPC2Config.prior_mean)",
    )  # fmt: skip
    p.add_argument(
        "--plan-without-termination", action="store_true",
        help="plan without the termination head's masks (episodic off; the head stays trained)",
    )  # fmt: skip
    p.add_argument(
        "--plan", nargs="*", default=[], metavar="FIELD=VALUE",
        help="other TDMPC2Config planning fields for the MPPI rows, e.g. temperature=0.05 "
        "num_elites=64 (ints and floats as written)",
    )  # fmt: skip
    args = p.parse_args()
    extra_planner = dict(_plan_field(item) for item in args.plan)

    run = Path(args.run_dir)
    cfg = RunConfig.from_dict(json.loads((run / "config.json").read_text()))
    if args.dynamics is not None:
        cfg = with_dynamics(cfg, args.dynamics)
    if args.track is not None:
        cfg = with_track(cfg, args.track)
    f = cfg.finetune
    env = RacingVectorEnv(
        num_envs=args.cars,
        track=f.track,
        dynamics=f.dynamics,
        surface=f.surface,
        max_episode_steps=args.max_steps,
        start=args.start,
    )
    core = env.core
    policies = {"random policy": random_policy(args.seed), "reference driver": None}
    names = list(args.checkpoints)
    if args.snapshots:
        kept = sorted(p.stem for p in (run / "checkpoints").glob("pretrain-step-*.json"))
        if not kept:
            raise SystemExit(f"--snapshots: {run}/checkpoints holds no pretrain-step-* "
                             "(pretrain with --keep-every N)")  # fmt: skip
        names = kept + [n for n in names if n not in kept]
    for name in names:
        path = run / "checkpoints" / name
        if not path.with_suffix(".json").exists():
            print(f"skipping {name}: {path}.json not found")
            continue
        planner = planning_changes(args) | extra_planner
        tag = "".join(f" {k}={v}" for k, v in planner.items())
        tag += " explore" if args.explore else ""
        policies[f"tdmpc2 {name} (MPPI{tag})"] = planner_policy(
            path, cfg, args.cars, explore=args.explore, **planner
        )
        if args.policy_prior:
            policies[f"tdmpc2 {name} (pi{' explore' if args.explore else ''})"] = planner_policy(
                path, cfg, args.cars, True, explore=args.explore
            )
    print(
        f"track {f.track} ({core.length_m:.0f} m), dynamics {f.dynamics}, start {args.start}, "
        f"{args.cars} cars, cap {args.max_steps} steps"
    )
    header = f"{'policy':34s} {'mean m':>8s} {'median m':>9s} {'laps':>5s} {'timed':>6s} "
    print(header + f"{'best lap':>9s} {'return':>8s}  ends")
    rows = {}
    for name, policy in policies.items():
        core.seed([args.seed + i for i in range(args.cars)])
        core.reset()
        if policy is None:
            policy = driver_policy(core)
        infos = drive(core, policy, args.max_steps, reset=False)
        s = rows[name] = summarise(infos, core.length_m)
        lap = f"{s['best_lap_s']:.2f}" if s["best_lap_s"] else "-"
        print(
            f"{name:34s} {s['distance_mean_m']:8.0f} {s['distance_median_m']:9.0f} "
            f"{s['full_laps_driven']:5d} {s['timed_laps']:6d} {lap:>9s} "
            f"{s['return_mean']:8.1f}  {s['reasons']}",
            flush=True,
        )
    env.close()
    if args.out:
        blob = {"args": vars(args), "track": f.track, "dynamics": f.dynamics, "rows": rows}
        Path(args.out).write_text(json.dumps(blob, indent=1))


if __name__ == "__main__":
    main()
