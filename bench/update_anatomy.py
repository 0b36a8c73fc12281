"""Where a TD-MPC2 update's time goes (issue 18): one preset's update beside variants that each
remove one cost, and the same update at several batch sizes, all interleaved in one run.

Variants (each one change against the preset with the racing agent's termination head):
`num_q 2` (2 Q heads instead of 5: the ensemble's share), `num_bins 11` (11 value/reward
bins instead of 101: the two-hot heads' share), `episodic false` (no termination head).
None of them is the method; they only measure what each part costs. Each row also gives
the matrix products' FLOPs of its jaxpr (bench/flops.py) and their rate, so a row far below
the dense-layer rate is bound by something other than arithmetic (element-wise work, per-op
overhead, cache misses).

    python bench/update_anatomy.py [--preset cpu] [--batch 256] [--sizes 16 64 256 512]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tdmpc2 import _interleaved_ms, make_update  # noqa: E402
from flops import matmul_rate  # noqa: E402

from pia.tdmpc2 import config  # noqa: E402

VARIANTS = {"preset": {}, "num_q 2": {"num_q": 2}, "num_bins 11": {"num_bins": 11},
            "episodic false": {"episodic": False}}  # fmt: skip
"""Row label -> the TDMPC2Config fields it changes."""


def anatomy(preset: str, batch: int, sizes: list[int], repeats: int) -> dict:
    """{'variants': {label: {ms, ratio, gflop, gflop_per_s}}, 'batch_sizes': {B: {...}},
    'dense_gflop_per_s'}: the variants at `batch`, the preset alone at each of `sizes`."""
    # the racing agent's: 4 track + 2 source slots, the termination head on (AgentConfig)
    base = {"batch_size": batch, "num_tracks": 4, "num_sources": 2, "episodic": True}
    calls, flops = {}, {}
    for label, change in VARIANTS.items():
        calls[label], flops[label] = make_update(config.preset(preset, **{**base, **change}))
    for b in sizes:
        if b != batch:
            calls[f"B{b}"], flops[f"B{b}"] = make_update(
                config.preset(preset, **{**base, "batch_size": b})
            )
    ms = _interleaved_ms(calls, repeats)
    ms.setdefault(f"B{batch}", ms["preset"])
    flops.setdefault(f"B{batch}", flops["preset"])

    def row(key: str) -> dict:
        return {"ms": ms[key], "ratio": ms[key] / ms["preset"], "gflop": flops[key] / 1e9,
                "gflop_per_s": flops[key] / ms[key] / 1e6}  # fmt: skip

    cfg = config.preset(preset)
    return {
        "variants": {label: row(label) for label in VARIANTS},
        "batch_sizes": {b: row(f"B{b}") for b in sizes},
        "dense_gflop_per_s": matmul_rate(batch * (cfg.horizon + 1), cfg.mlp_dim) / 1e9,
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--sizes", nargs="*", type=int, default=[16, 64, 256, 512])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--json", default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    out = anatomy(args.preset, args.batch, args.sizes, args.repeats)
    out["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    print(f"{args.preset} update, batch {args.batch}; dense layers "
          f"{out['dense_gflop_per_s']:.1f} GFLOP/s")  # fmt: skip
    print(f"{'row':<16}{'ms':>9}{'x preset':>10}{'GFLOP':>8}{'GFLOP/s':>9}")
    for label, r in [*out["variants"].items(), *((f"batch {b}", r) for b, r in
                                                  out["batch_sizes"].items())]:  # fmt: skip
        print(f"{label:<16}{r['ms']:>9.1f}{r['ratio']:>10.2f}{r['gflop']:>8.3f}"
              f"{r['gflop_per_s']:>9.1f}")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
