"""The torch-manifold command: demo output, bench discovery, argument handling."""
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from torch_manifold import cli


def test_quick_demo_writes_the_figures_and_projects_onto_the_manifold(tmp_path, capsys):
    summary = cli.run_demo(tmp_path / "demo", quick=True, progress=False)
    out = capsys.readouterr().out
    assert "samples" in out and "projection + refinement success" in out
    for key in ("manifold", "fields", "self_motion", "projection"):
        img = mpimg.imread(summary["files"][key])
        assert float(np.std(img[..., :3])) > 0.02, key  # a picture, not a blank canvas
    assert summary["samples"] >= 10
    assert summary["refined_success"] >= 0.9
    assert summary["refined_residual_max"] < 1e-8
    # one field step from uniform random configurations already lands near the manifold
    assert summary["one_step_residual_median"] < 0.2


def test_find_benchmarks_needs_a_checkout(tmp_path):
    assert cli.find_benchmarks([tmp_path]) is None
    (tmp_path / "torch_manifold").mkdir()
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_x.py").write_text("")
    nested = tmp_path / "a" / "b"
    nested.mkdir(parents=True)
    assert cli.find_benchmarks([nested]) == (tmp_path / "benchmarks").resolve()


def test_bench_outside_a_checkout_explains_itself(tmp_path, capsys):
    assert cli.run_bench(quick=True, progress=False, roots=[tmp_path]) == 2
    assert "source checkout" in capsys.readouterr().err


def test_bench_runs_each_script_when_there_is_no_runner(tmp_path, capsys, monkeypatch):
    (tmp_path / "torch_manifold").mkdir()
    bench = tmp_path / "benchmarks"
    bench.mkdir()
    (bench / "__init__.py").write_text("")
    (bench / "bench_square.py").write_text(
        "def run(quick):\n    return [{'n': k, 'square': float(k * k)} for k in (2, 3)]\n"
    )
    (bench / "bench_told.py").write_text("def main(argv):\n    print('told', argv)\n")
    (bench / "bench_broken.py").write_text("def run(quick):\n    raise RuntimeError('no')\n")
    monkeypatch.setattr(sys, "path", list(sys.path))
    for name in [m for m in sys.modules if m == "benchmarks" or m.startswith("benchmarks.")]:
        monkeypatch.delitem(sys.modules, name)
    assert cli.run_bench(quick=True, progress=False, roots=[tmp_path]) == 1  # one script failed
    out = capsys.readouterr().out
    assert "## bench_square" in out and "| 3 | 9 |" in out
    assert "told ['--quick']" in out
    assert "failed: RuntimeError: no" in out


def test_python_dash_m_prints_help_and_rejects_unknown_commands():
    ok = subprocess.run([sys.executable, "-m", "torch_manifold", "--help"], capture_output=True, text=True)
    assert ok.returncode == 0 and "demo" in ok.stdout and "bench" in ok.stdout
    with pytest.raises(SystemExit) as exc:
        cli.main(["plot"])
    assert exc.value.code == 2
