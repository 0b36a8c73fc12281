"""Device check (issue 18): what pia runs on the accelerator JAX finds, in one short script.

1. The devices JAX uses (no device is named anywhere in pia: the default one runs it) and
   that learning stays float32 there (parameters and update metrics).
2. TD-MPC2 at the `paper` preset (~5M parameters, Table 18): plan latency with the
   tdmpc2 uncertainty penalty and without it (the paper's real-time budget is 40 ms at
   25 Hz; the target on a GPU is <= 10 ms with the penalty), and the update at batch 1024
   (bench/bench_tdmpc2.py's functions: calls interleaved, medians).
3. A slice of `cli.py run --preset paper`: the paper preset's model and planner on one
   driver dataset per source, a few hundred updates and one short finetuning episode, each
   stage timed (it shows the pipeline runs on the device end to end, not its result).

On a GPU: `pip install -e ".[gpu]"` (jax with CUDA 12), then
    python bench/device_check.py --json device_check.json
On a CPU it runs the same (slowly; `--preset tiny --run-preset smoke --updates 20` for a
quick look) and says
which platform it measured. Figures go to reference/benchmarks.md with machine and date.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_tdmpc2 import bench_plan, bench_update  # noqa: E402

from pia.env.actions import ACT_DIM  # noqa: E402
from pia.env.observation import OBS_DIM  # noqa: E402
from pia.tdmpc2 import agent, config  # noqa: E402


def float32_learning(preset: str) -> dict:
    """dtypes of a fresh agent's parameters and of one update's metrics on the device."""
    cfg = config.preset(preset, batch_size=8)
    state = agent.init(jax.random.PRNGKey(0), cfg, OBS_DIM, ACT_DIM)
    rng = np.random.default_rng(0)
    H = cfg.horizon
    batch = agent.check_batch(
        {"obs": rng.normal(size=(8, H + 1, OBS_DIM)), "action": rng.uniform(-1, 1, (8, H, ACT_DIM)),
         "reward": rng.normal(size=(8, H)), "terminated": np.zeros((8, H)),
         "track_id": np.zeros(8, int), "source_id": np.zeros(8, int)},
        cfg, OBS_DIM, ACT_DIM,
    )  # fmt: skip
    state, metrics = agent.update_jit(state, cfg, batch)
    params = {str(a.dtype) for a in jax.tree_util.tree_leaves(state.params)}
    out = {str(jnp.asarray(v).dtype) for v in metrics.values()}
    leaf = jax.tree_util.tree_leaves(state.params)[0]
    where = sorted({d.platform for d in leaf.devices()})
    return {"param_dtypes": sorted(params), "metric_dtypes": sorted(out), "params_on": where}


def run_slice(preset: str, updates: int, out: Path) -> dict:
    """`cli.py run --preset PRESET` made small: one driver dataset of one training track and
    of the finetuning track's ODE, `updates` offline updates, one finetuning episode."""
    from pia.commands import main as pia

    stages = {}
    flags = ["--preset", preset, "--run-dir", str(out), "--buffer.generator", "driver",
             "--buffer.episodes", "1", "--buffer.num_envs", "1",
             "--buffer.max_episode_steps", "250",
             "--buffer.sim_tracks", "alder", "--buffer.ode_tracks", "oval",
             "--finetune.track", "oval", "--pretrain.steps", str(updates),
             "--pretrain.checkpoint_every", str(updates), "--pretrain.log_every", str(updates),
             "--finetune.episodes", "1", "--finetune.max_episode_steps", "250"]  # fmt: skip
    for stage in ("build-buffer", "pretrain", "finetune"):
        t0 = time.perf_counter()
        code = pia([stage, *flags])
        stages[f"{stage}_s"] = round(time.perf_counter() - t0, 2)
        if code != 0:
            stages["failed"] = stage
            break
    return stages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="paper", help="pia.tdmpc2 preset timed (default paper)")
    ap.add_argument("--run-preset", default="paper", help="`cli.py run` preset of the slice")
    ap.add_argument("--repeats", type=int, default=20, help="timed calls per variant")
    ap.add_argument("--updates", type=int, default=200, help="offline updates of the run slice")
    ap.add_argument("--no-run", action="store_true", help="skip the `cli.py run` slice")
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args()
    devices = jax.devices()
    results = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "jax": jax.__version__,
        "devices": [str(d) for d in devices],
        "platform": devices[0].platform,
        "preset": args.preset,
        "run_preset": args.run_preset,
    }
    if results["platform"] == "cpu":
        print("note: JAX found no accelerator; these are CPU figures", flush=True)
    results["float32"] = float32_learning(args.preset)
    print("float32:", json.dumps(results["float32"]), flush=True)
    plan = bench_plan(args.preset, args.repeats)
    results["plan_ms"] = {k: round(v, 3) for k, v in plan.items()}
    print("plan:", json.dumps(results["plan_ms"]), flush=True)
    update = bench_update(args.preset, 1024, max(3, args.repeats // 4))
    results["update_ms_batch1024"] = round(update["update_ms/batch1024"], 3)
    results["update_batch1024"] = {k: round(v, 4) for k, v in update.items()}
    print("update, batch 1024:", json.dumps(results["update_batch1024"]), flush=True)
    ms = plan["plan_ms/tdmpc2"]
    budget = {"plan_ms/tdmpc2 <= 10 (GPU target)": ms <= 10.0,
              "plan_ms/tdmpc2 <= 40 (real-time, 25 Hz)": ms <= 40.0}  # fmt: skip
    results["targets_met"] = budget
    print("targets:", json.dumps(budget), flush=True)
    if not args.no_run:
        with tempfile.TemporaryDirectory() as tmp:
            results["run_slice"] = run_slice(args.run_preset, args.updates, Path(tmp) / "run")
        print("run slice:", json.dumps(results["run_slice"]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
