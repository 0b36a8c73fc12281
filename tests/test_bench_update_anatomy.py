"""bench/update_anatomy.py: the FLOP counts move the way each variant's change says (fewer Q
heads, fewer bins, no termination head: less; a larger batch: more), and the whole bench
gives every row a time (slow: it compiles five updates)."""

import pytest
from bench_scripts import load_bench


def test_each_variant_removes_matrix_products_from_the_update():
    bench = load_bench("update_anatomy")
    base = {"batch_size": 8, "num_tracks": 4, "num_sources": 2, "episodic": True}
    flops = {
        label: bench.make_update(bench.config.preset("tiny", **{**base, **change}))[1]
        for label, change in bench.VARIANTS.items()
    }  # traced, not compiled
    assert all(flops[label] < flops["preset"] for label in bench.VARIANTS if label != "preset")
    bigger = bench.make_update(bench.config.preset("tiny", **{**base, "batch_size": 16}))[1]
    assert bigger == pytest.approx(2 * flops["preset"], rel=0.05)  # linear in the batch


@pytest.mark.slow  # ~1 min of CPU idle, most of it compiling five updates
def test_anatomy_gives_every_row_a_time(tmp_path, capsys):
    bench = load_bench("update_anatomy")
    out = bench.main(["--preset", "tiny", "--batch", "8", "--sizes", "8", "16", "--repeats",
                      "1", "--json", str(tmp_path / "a.json")])  # fmt: skip
    rows = {**out["variants"], **{f"B{b}": r for b, r in out["batch_sizes"].items()}}
    assert set(out["variants"]) == set(bench.VARIANTS) and set(out["batch_sizes"]) == {8, 16}
    assert all(r["ms"] > 0 and r["gflop"] > 0 for r in rows.values())
    assert out["variants"]["preset"]["ratio"] == 1.0
    assert out["batch_sizes"][8]["ms"] == out["variants"]["preset"]["ms"]  # the same call
    assert (tmp_path / "a.json").exists() and "num_bins 11" in capsys.readouterr().out
