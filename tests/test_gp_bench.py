"""The GP benchmark runs in quick mode and its rows carry real measurements."""
import importlib.util
import pathlib


def test_bench_gp_quick_rows():
    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_gp.py"
    spec = importlib.util.spec_from_file_location("bench_gp", path)
    bench = importlib.util.module_from_spec(spec)
    import sys

    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(bench)
        rows = bench.run(quick=True)
    finally:
        sys.path.remove(str(path.parent))
    tables = {r["table"] for r in rows}
    assert tables == {"construction", "throughput", "latency", "accuracy"}
    for r in rows:
        if r["table"] == "throughput":
            assert r["queries_per_s"] > 0
        if r["table"] == "construction" and "max_abs_dd" in r:
            assert r["max_abs_dd"] < 1e-3
        if r["table"] == "accuracy":
            assert 0 < r["rmse d<0.5"] < 0.05
    assert bench.table(rows).count("###") == 4
