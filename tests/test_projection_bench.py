"""The projection benchmark runs in quick mode; its derived columns follow from its measurements, its
flags agree with its independent success test, and the refinement finishes what the field starts."""
import importlib.util
import math
from pathlib import Path

import pytest


def _load():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_projection.py"
    spec = importlib.util.spec_from_file_location("bench_projection", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def quick_rows():
    bench = _load()
    return bench, bench.run(quick=True)


def test_success_rows_are_consistent_and_honest(quick_rows):
    bench, rows = quick_rows
    success = [r for r in rows if r["table"] == "success"]
    assert {r["robot"] for r in success} == {"planar", "panda"}
    for robot in ("planar", "panda"):
        mine = [r for r in success if r["robot"] == robot]
        base = mine[0]
        assert base["method"] == "IK from scratch: solve_ik"
        for r in mine:
            k = r["successes"]
            assert r["success"] == round(k / r["N"], 3)
            assert r["ms/solution"] == pytest.approx(1e3 * r["seconds"] / k) if k else math.isinf(r["ms/solution"])
            assert r["speedup"] == pytest.approx(base["ms/solution"] / r["ms/solution"])
        projected = [r for r in mine if r["method"].startswith("project")]
        assert projected
        for r in projected:
            assert r["success"] >= 0.9  # refinement finishes what the field starts
            assert r["false converged"] == 0  # a converged flag never covers a failed row
            assert float(r["field-only success"]) <= r["success"]
            assert float(r["field-only median residual"]) > bench.POS_TOL  # the field alone is not IK-exact
            saved = base["ms/solution"] - r["ms/solution"]
            if saved > 0:  # "build s" is shown rounded to 1 ms
                assert abs(r["break-even solutions"] - 1e3 * r["build s"] / saved) <= 0.5 + 0.5 / saved


def test_latency_rows_are_consistent(quick_rows):
    bench, rows = quick_rows
    latency = [r for r in rows if r["table"] == "latency"]
    assert {r["op"] for r in latency} >= {"gp.query", "project max_steps=1 (safeguarded)"}
    for r in latency:
        batch_col = next(c for c in r if c.startswith("B=") and c != "B=1 ms")
        batch = int(batch_col[2:].split()[0])
        assert r["throughput /s"] == pytest.approx(batch / (r[batch_col] / 1e3))
        assert r["vs paper 0.04 ms"] == pytest.approx(r["B=1 ms"] / 0.04)


def test_report_prints_both_tables(quick_rows, capsys, monkeypatch):
    bench, rows = quick_rows
    monkeypatch.setattr(bench, "run", lambda quick: rows)
    bench.main(["--quick"])
    out = capsys.readouterr().out
    assert "### success" in out and "### latency" in out and "| robot |" in out and "false converged" in out
