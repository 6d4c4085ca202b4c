"""The sampling-speed benchmark's single-manifold rows: every ratio is the quotient of the timings it reports, the
sequential random IK (the seed's baseline) is timed beside the batched one, and the table renders them."""
import torch

from benchmarks import bench_speed
from torch_manifold import PlanarArm


def test_single_rows_report_batched_and_sequential_random_ik(monkeypatch):
    arm = PlanarArm(bench_speed.PLANAR_LINKS)
    target = torch.tensor(bench_speed.PLANAR_TARGET, dtype=torch.float64)
    monkeypatch.setattr(bench_speed, "_cases", lambda quick: [("planar beta=1.0", arm, target, dict(step=1.0), 1.4)])
    rows = bench_speed.single_rows(quick=True)
    assert len(rows) == 1
    r = rows[0]
    assert r["samples"] == 15 and r["fast_residual"] <= 1e-6
    for key in ("fast_ms", "general_ms", "fast_rik_ms", "general_rik_ms", "seq_rik_ms"):
        assert r[key] > 0, key
    assert r["fast_ratio_rik"] == r["fast_ms"] / r["fast_rik_ms"]
    assert r["ratio_seq_rik"] == r["fast_ms"] / r["seq_rik_ms"]
    assert r["general_ratio_rik"] == r["general_ms"] / r["general_rik_ms"]
    header, rule, line = bench_speed.tables(rows).splitlines()
    assert "sequential RIK ms" in header and header.count("|") == rule.count("|") == line.count("|") == 14
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[0] == "planar beta=1.0" and cells[9] == format(r["ratio_seq_rik"], ".2f")
