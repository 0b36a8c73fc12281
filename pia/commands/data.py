"""`cli.py data info PATH...`: summary of datasets (episodes, steps, tracks, sources, return
and length statistics). A PATH that is not a dataset but holds datasets one level down is
expanded to them. `data export PATH --format minari` and `data import SOURCE OUT` convert to
and from Minari (pia.interop.minari; the `minari` extra)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from pia.store.schema import MANIFEST


def _expand(paths: list[str]) -> list[Path]:
    out = []
    for p in map(Path, paths):
        if (p / MANIFEST).is_file():
            out.append(p)
            continue
        inner = sorted(q.parent for q in p.glob(f"*/{MANIFEST}")) if p.is_dir() else []
        if not inner:
            raise FileNotFoundError(f"{p}: not a pia dataset and holds none")
        out.extend(inner)
    return out


def _stats(x: np.ndarray) -> dict[str, float]:
    if len(x) == 0:
        return {}
    return {
        "mean": float(x.mean()),
        "std": float(x.std()),
        "min": float(x.min()),
        "max": float(x.max()),
    }


def summarize(path: Path, verify: bool = False) -> dict:
    """The summary `data info` prints for one dataset, as a JSON-ready dict. verify: also
    check every committed byte against the manifest's checksums (reads the whole dataset)."""
    from pia.store.dataset import Dataset

    ds = Dataset.open(path)
    t = ds.episodes
    extra = {"verified": ds.verify()} if verify else {}
    if ds.meta.episode_params:  # e.g. the grip of an ODE grip family, per episode
        extra["episode_params"] = {n: _stats(ds.episode_param(n)) for n in ds.meta.episode_params}
    return {
        "path": str(path),
        "meta": ds.meta.to_json(),
        "episodes": ds.num_episodes,
        "transitions": ds.num_transitions,
        "terminated": int(t.terminated.sum()),
        "truncated": int(t.truncated.sum()),
        "return": _stats(t.ret),
        "length": _stats(t.length.astype(np.float64)),
        **extra,
    }


def _fmt(s: dict[str, float]) -> str:
    if not s:
        return "n/a"
    return f"mean {s['mean']:.4g} std {s['std']:.4g} min {s['min']:.4g} max {s['max']:.4g}"


def run_info(args) -> int:
    verify = getattr(args, "verify", False)
    summaries = [summarize(p, verify) for p in _expand(args.paths)]
    if args.json:
        print(json.dumps(summaries, indent=1))
        return 0
    for s in summaries:
        m = s["meta"]
        print(f"{s['path']}")
        print(
            f"  track {m['track_id']}  source {m['source_id']}  surface {m['surface']}  "
            f"dynamics {m['dynamics'] or '-'}  policy {m['policy'] or '-'}  seed {m['seed']}"
        )
        print(
            f"  layout {m['obs_layout']} (obs_dim {m['obs_dim']})  actions "
            f"{m['action_semantics']} (act_dim {m['act_dim']})  pia {m['code_version']}"
        )
        print(
            f"  episodes {s['episodes']}  steps {s['transitions']}  terminated "
            f"{s['terminated']}  truncated {s['truncated']}"
        )
        print(f"  return: {_fmt(s['return'])}")
        print(f"  length: {_fmt(s['length'])}")
        for name, stats in s.get("episode_params", {}).items():
            print(f"  {name} per episode: {_fmt(stats)}")
        if "verified" in s:
            ok = "all committed bytes match" if s["verified"] else "none (written before them)"
            print(f"  checksums: {ok}")
    if len(summaries) > 1:
        tracks = sorted({s["meta"]["track_id"] for s in summaries})
        sources = sorted({s["meta"]["source_id"] for s in summaries})
        print(
            f"total: {len(summaries)} datasets, "
            f"{sum(s['episodes'] for s in summaries)} episodes, "
            f"{sum(s['transitions'] for s in summaries)} steps, tracks {tracks}, "
            f"sources {sources}"
        )
    return 0


def _no_minari(command: str, err: ImportError) -> int:
    print(f"data {command}: error: {err}", file=sys.stderr)
    return 2


def run_export(args) -> int:
    from pia.interop.minari import export_minari

    try:
        out = export_minari(
            args.path, args.name, args.minari_root, with_env=not args.no_env, author=args.author
        )
    except ImportError as err:
        return _no_minari("export", err)
    print(f"wrote Minari dataset {out}")
    return 0


def run_import(args) -> int:
    from pia.interop.minari import import_minari

    try:
        out = import_minari(args.source, args.out, args.minari_root)
    except ImportError as err:
        return _no_minari("import", err)
    s = summarize(out)
    print(f"wrote {out}: {s['episodes']} episodes, {s['transitions']} steps")
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "data", help="inspect datasets of the transition store; export/import Minari"
    )
    sub = parser.add_subparsers(dest="data_command", required=True)
    info = sub.add_parser("info", help="summary: episodes, steps, tracks, sources, returns")
    info.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="dataset directory, or a folder of dataset directories",
    )
    info.add_argument("--json", action="store_true", help="print the summaries as JSON")
    info.add_argument(
        "--verify",
        action="store_true",
        help="read every committed byte and check it against the manifest's checksums",
    )
    info.set_defaults(func=run_info)
    root_help = "Minari's datasets folder (default: $MINARI_DATASETS_PATH, else ~/.minari/datasets)"
    export = sub.add_parser("export", help="write a dataset in another format (Minari)")
    export.add_argument("path", metavar="PATH", help="store dataset directory")
    export.add_argument("--format", choices=["minari"], required=True, help="output format")
    export.add_argument("--name", help="Minari dataset id (default pia/<track>-<source>-v0)")
    export.add_argument("--minari-root", help=root_help)
    export.add_argument("--author", help="author recorded in the Minari metadata")
    export.add_argument(
        "--no-env",
        action="store_true",
        help="store the spaces without the pia/Racing-v0 env spec (a track load_track cannot "
        "rebuild); recover_environment() is then unavailable",
    )
    export.set_defaults(func=run_export)
    imp = sub.add_parser(
        "import",
        help="read a Minari dataset into the store (the checks of --buffer.datasets)",
    )
    imp.add_argument("source", metavar="SOURCE", help="Minari dataset directory or local id")
    imp.add_argument("out", metavar="OUT", help="new store dataset directory")
    imp.add_argument("--minari-root", help=root_help)
    imp.set_defaults(func=run_import)
