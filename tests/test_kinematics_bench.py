"""The kinematics benchmark runs (quick mode) and its two implementations agree."""
import importlib.util
import pathlib

import pytest

pytest.importorskip("pytorch_kinematics")


def test_bench_kinematics_quick_rows():
    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_kinematics.py"
    spec = importlib.util.spec_from_file_location("bench_kinematics", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = bench.run(quick=True, batches=(1, 10))
    assert [r["B"] for r in rows] == [1, 10]
    for r in rows:
        assert r["max_abs_diff"] < 1e-6 and r["ours_us"] > 0 and r["ratio"] > 0
    assert bench.table(rows).count("\n") == 3
