"""The reproduction report runs end to end in quick mode and produces every table (no timing asserted)."""
import pytest

report = pytest.importorskip("benchmarks.report")


def test_quick_report_has_every_table(tmp_path):
    text, results = report.build(quick=True, log=lambda m: None)
    failed = [name for name, rows in results.items() if not rows]
    assert not failed, f"benchmark scripts failed: {failed}\n{text}"
    for heading in ("## Table I", "## Table II", "## Table III", "## Figures in the text", "ODE null-space tracer",
                    "pytorch-kinematics", "exact dense", "## Workspace atlas"):
        assert heading in text, heading
    # the paper's figures sit beside ours: every Table I setting of the quick run has a paper value
    table_i = text.split("## Table I")[1].split("##")[0]
    body = [ln for ln in table_i.splitlines() if ln.startswith("| ") and not ln.startswith("| method")]
    assert body and all(" - |" not in ln.split("|")[3] for ln in body)
    # the ODE peer drifts with Euler steps while the projected traversal does not
    ode = results["peers"]
    ours = [r for r in ode if r["method"].startswith("ours")]
    euler = [r for r in ode if r["method"] == "ODE Euler"]
    assert all(r["max_residual"] < 1e-5 for r in ours)
    assert all(r["max_residual"] > 1e-3 for r in euler)
