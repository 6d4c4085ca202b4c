"""The projection benchmark runs in quick mode and its rows carry the measured quantities."""
import importlib.util
from pathlib import Path


def _load():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_projection.py"
    spec = importlib.util.spec_from_file_location("bench_projection", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_benchmark_rows(capsys):
    bench = _load()
    rows = bench.run(quick=True)
    success = [r for r in rows if r["table"] == "success"]
    latency = [r for r in rows if r["table"] == "latency"]
    assert {r["robot"] for r in success} == {"planar", "panda"}
    for r in success:
        assert 0.0 <= r["success"] <= 1.0 and r["ms/solution"] > 0 and r["speedup"] > 0
    projected = [r for r in success if r["method"].startswith("project")]
    assert projected and all(r["success"] >= 0.9 for r in projected)  # refinement finishes what the field starts
    assert all(r["B=1 ms"] > 0 and r["throughput /s"] > 0 for r in latency)
    bench.main(["--quick"])
    out = capsys.readouterr().out
    assert "### success" in out and "| robot |" in out
