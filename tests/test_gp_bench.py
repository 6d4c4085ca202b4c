"""The GP benchmark runs in quick mode and its rows carry the properties the tables claim (no timing asserts)."""
import importlib.util
import math
import pathlib
import sys


def _bench():
    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_gp.py"
    spec = importlib.util.spec_from_file_location("bench_gp", path)
    bench = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(bench)
        return bench, bench.run(quick=True)
    finally:
        sys.path.remove(str(path.parent))


def test_bench_gp_quick_rows():
    bench, rows = _bench()
    tables = {r["table"] for r in rows}
    assert tables == {"construction", "throughput", "latency", "small_batch", "accuracy"}
    for r in rows:
        for key, value in r.items():
            if isinstance(value, float) and key != "paper_s":
                assert math.isfinite(value) and value >= 0, (r["table"], key)
    planar = next(r for r in rows if r["table"] == "construction" and r["case"].startswith("planar3"))
    assert planar["N"] == 35 and planar["lengthscale"] == 0.3  # the documented rule: 0.6 * beta
    sparse = next(r for r in rows if r["table"] == "construction" and "max_abs_dd" in r)
    assert sparse["max_abs_dd"] < 1e-3 and 1 <= sparse["cg_iter"] <= 30
    accuracy = {(r["kernel"], r["distance"]): r for r in rows if r["table"] == "accuracy"}
    assert len(accuracy) == 6
    for kernel in ("euclidean", "periodic chordal", "periodic wrap"):
        paper, two = accuracy[(kernel, "paper")], accuracy[(kernel, "two_scale")]
        assert 0 < paper["rmse d<0.5"] < 0.05
        assert two["rmse d<0.5"] < 0.75 * paper["rmse d<0.5"]  # the curvature correction pays off
    # the Euclidean rows measure the paper's kernel (the planar samples wrap, so that is asked for explicitly)
    assert accuracy[("euclidean", "two_scale")]["lengthscale"] == 0.4
    small = [r for r in rows if r["table"] == "small_batch"]
    assert {(r["case"].split()[0], r["op"]) for r in small} == {
        (case, op) for case in ("planar3", "panda") for op in ("fit", "query B=1", "project B=1", "query B=1000")}
    wide = [r for r in small if r["op"] == "query B=1000"]  # the throughput rows: auto against torch
    assert all(r["queries_per_s"] > 0 and r["torch_queries_per_s"] > 0 for r in wide)
    assert {r["N"] for r in small} == {35, 31}  # the paper's planar case and the Panda pose case
    assert bench.table(rows).count("###") == 5
