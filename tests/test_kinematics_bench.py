"""The kinematics benchmark runs (quick mode), its implementations agree, and its tables render."""
import importlib.util
import pathlib

import pytest

from torch_manifold.tasks.fused_kernel import numba_available

pytest.importorskip("pytorch_kinematics")


def _bench():
    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_kinematics.py"
    spec = importlib.util.spec_from_file_location("bench_kinematics", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_bench_kinematics_quick_rows():
    from torch_manifold.kinematics.pinocchio_chain import pinocchio_available

    bench = _bench()
    rows = bench.run(quick=True, batches=(1, 10), small_batches=(1, 4))
    fk = [r for r in rows if r["table"] == "fk"]
    assert [r["B"] for r in fk] == [1, 10]
    for r in fk:
        assert r["max_abs_diff"] < 1e-6 and r["ours_us"] > 0 and r["ratio"] > 0
    lin = [r for r in rows if r["table"] == "linearize"]
    assert [r["B"] for r in lin] == ([1, 4] if pinocchio_available() else [])
    for r in lin:  # the backends were checked to agree before timing
        assert r["max_abs_diff"] < 1e-9 and r["auto_backend"] == ("numba" if numba_available() else "pinocchio")
        timed = ("torch_us", "pinocchio_us", "auto_us", "public_us", "numpy_kernel_us", "pin_fk_jac_us",
                 "numpy_fk_jac_us")
        assert all(r[k] > 0 for k in timed)
    planar = [r for r in rows if r["table"] == "planar"]
    assert [r["B"] for r in planar] == [1, 4] and all(r["max_abs_diff"] < 1e-12 for r in planar)
    text = bench.table(rows)
    assert text.count("\n") == 3 + (5 + len(lin) if lin else 0) + 5 + len(planar)
    assert ("pinocchio FK+J alone" in text) == bool(lin)

