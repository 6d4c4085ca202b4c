"""The torch-manifold command: demo output, bench discovery, and user errors as one line on stderr."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from torch_manifold import cli, robots

CLI_DIR = Path(cli.__file__).resolve().parent  # the command's package: one module per sub-command


def _one_error_line(err: str) -> str:
    """The single stderr line of a user error (and proof that it is one line without a traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("torch-manifold: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test if the demo starts computing (its checks come first)."""
    def refuse(*args, **kwargs):
        raise AssertionError("the demo started computing before checking its arguments")

    monkeypatch.setattr(robots, "load", refuse)


def test_quick_demo_writes_the_figures_and_projects_onto_the_manifold(tmp_path, capsys):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = cli.run_demo(tmp_path / "demo", quick=True, progress=False)
    deprecated = [w for w in caught
                  if issubclass(w.category, DeprecationWarning) and Path(w.filename).resolve().parent == CLI_DIR]
    assert not deprecated, [str(w.message) for w in deprecated]  # the demo uses the library's current names
    out = capsys.readouterr().out
    assert "samples" in out and "projection + refinement success" in out
    for key in ("manifold", "fields", "self_motion", "projection", "overview"):
        img = mpimg.imread(summary["files"][key])
        assert float(np.std(img[..., :3])) > 0.02, key  # a picture, not a blank canvas
    assert summary["samples"] >= 10
    assert summary["refined_success"] >= 0.9
    assert summary["refined_residual_max"] < 1e-8
    # one field step from uniform random configurations already lands near the manifold
    assert summary["one_step_residual_median"] < 0.2
    assert set(summary["stage_s"]) == {"compiled loops", "robot", "sampling", "GP fit", "projection", "figures"}
    # the compile (or cache load) is its own line, never part of the sampling time
    assert "compiled loops, first use (cached after)" in out
    assert summary["compile_s"] <= summary["stage_s"]["compiled loops"] + 1e-9
    assert summary["sampling_s"] < 1.0


def test_warmup_command_reports_each_part(capsys, monkeypatch):
    from torch_manifold import warmup

    ran = []
    monkeypatch.setattr(warmup, "_WORK", {name: (lambda name=name: ran.append(name)) for name in warmup.PARTS})
    monkeypatch.setattr(warmup, "numba_available", lambda: True)
    assert cli.main(["warmup"]) == 0
    out = capsys.readouterr().out
    assert ran == list(warmup.PARTS)
    assert all(name in out for name in warmup.PARTS) and "total" in out and "numba cache" in out


def test_warm_up_compiles_the_gp_loops_and_refuses_unknown_parts():
    from torch_manifold.errors import ManifoldError
    from torch_manifold.jit import numba_available
    from torch_manifold.warmup import warm_up

    seconds = warm_up(("gp field",))
    assert list(seconds) == (["gp field"] if numba_available() else [])
    with pytest.raises(ManifoldError, match="unknown warm-up parts"):
        warm_up(("gp", ))


def test_demo_onto_an_existing_file_is_one_line_and_leaves_the_file_alone(tmp_path, capsys, no_compute):
    target = tmp_path / "figures.png"
    target.write_bytes(b"keep me")
    assert cli.main(["demo", "--out", str(target), "--no-progress"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(target) in line and "existing file" in line
    assert target.read_bytes() == b"keep me"


def test_demo_under_a_file_cannot_create_its_folder(tmp_path, capsys, no_compute):
    (tmp_path / "a_file").write_text("")
    out = tmp_path / "a_file" / "figures"
    assert cli.main(["demo", "--out", str(out), "--no-progress"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"cannot write to --out {out}" in line and "Not a directory" in line


def test_demo_into_a_read_only_folder_is_one_line(tmp_path, capsys, monkeypatch, no_compute):
    # root ignores file modes, so the refusal of the operating system is simulated where the probe writes
    def read_only(*args, dir=None, **kwargs):
        raise PermissionError(13, "Permission denied", str(dir))

    monkeypatch.setattr(tempfile, "TemporaryFile", read_only)
    assert cli.main(["demo", "--out", str(tmp_path), "--no-progress"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == f"torch-manifold: error: cannot write to --out {tmp_path}: Permission denied"


@pytest.mark.parametrize("argv, expected", [
    (["plot"], "invalid choice: 'plot'"),
    ([], "the following arguments are required: command"),
    (["demo", "--seed", "abc"], "argument --seed: invalid int value: 'abc'"),
    (["demo", "--colour"], "unrecognized arguments: --colour"),
    (["bench", "--out", "x"], "unrecognized arguments: --out x"),
])
def test_bad_command_lines_are_one_line_with_status_2(argv, expected, capsys, no_compute):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    line = _one_error_line(capsys.readouterr().err)
    assert expected in line and "--help" in line


@pytest.mark.parametrize("seed", ["-1", str(2**63)])
def test_out_of_range_seed_is_one_line(seed, tmp_path, capsys, no_compute):
    assert cli.main(["demo", "--seed", seed, "--out", str(tmp_path / "d"), "--no-progress"]) == 2
    assert f"--seed must be an integer in [0, 2**63), got {seed}" in _one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "d").exists()  # refused before the folder was made


def test_missing_optional_dependency_names_the_extra(tmp_path, capsys, monkeypatch, no_compute):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # `import tqdm` now raises ImportError
    assert cli.main(["demo", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "needs tqdm: pip install 'torch-manifold[viz]'" in _one_error_line(capsys.readouterr().err)


def test_internal_errors_keep_their_traceback(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("a bug inside the library")

    monkeypatch.setattr(robots, "load", broken)
    with pytest.raises(RuntimeError, match="a bug inside the library"):
        cli.main(["demo", "--out", str(tmp_path), "--no-progress"])


def test_interrupt_is_one_line_with_status_130(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(robots, "load", interrupted)
    assert cli.main(["demo", "--out", str(tmp_path), "--no-progress"]) == 130
    assert capsys.readouterr().err.strip() == "torch-manifold: interrupted"


def test_the_process_prints_one_line_for_a_user_error_and_a_traceback_for_a_bug(tmp_path):
    (tmp_path / "file").write_text("")
    user = subprocess.run([sys.executable, "-m", "torch_manifold", "demo", "--out", str(tmp_path / "file")],
                          capture_output=True, text=True, cwd=tmp_path)
    assert user.returncode == 2 and user.stdout == ""
    _one_error_line(user.stderr)
    bug = ("import sys, torch_manifold.cli as cli, torch_manifold.robots as r\n"
           "r.load = lambda *a, **k: 1 / 0\n"
           f"sys.exit(cli.main(['demo', '--out', {str(tmp_path / 'out')!r}, '--no-progress']))\n")
    crash = subprocess.run([sys.executable, "-c", bug], capture_output=True, text=True, cwd=tmp_path)
    assert crash.returncode == 1
    assert "Traceback" in crash.stderr and crash.stderr.strip().endswith("ZeroDivisionError: division by zero")


def test_prepare_out_accepts_an_existing_folder_and_creates_a_missing_one(tmp_path):
    assert cli.prepare_out(tmp_path) == tmp_path
    nested = tmp_path / "a" / "b"
    assert cli.prepare_out(str(nested)) == nested and nested.is_dir()
    assert list(nested.iterdir()) == []  # the write probe leaves nothing behind
    with pytest.raises(cli.CommandError, match="existing file"):
        cli.prepare_out(Path(__file__))
    with pytest.raises(ValueError):  # a CommandError is one of the library's ManifoldError (ValueError) checks
        cli.check_seed(-3)


def _search_only(monkeypatch, root):
    """Make the command look for benchmarks/ from ``root`` only (not from the cwd or this checkout)."""
    find = cli.find_benchmarks
    monkeypatch.setattr(cli.bench, "find_benchmarks", lambda roots=None: find([root]))


def test_find_benchmarks_needs_a_checkout(tmp_path):
    assert cli.find_benchmarks([tmp_path]) is None
    (tmp_path / "torch_manifold").mkdir()
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_x.py").write_text("")
    nested = tmp_path / "a" / "b"
    nested.mkdir(parents=True)
    assert cli.find_benchmarks([nested]) == (tmp_path / "benchmarks").resolve()


def test_bench_outside_a_checkout_explains_itself(tmp_path, capsys, monkeypatch):
    with pytest.raises(cli.CommandError, match="source checkout"):
        cli.run_bench(quick=True, progress=False, roots=[tmp_path])
    _search_only(monkeypatch, tmp_path)
    assert cli.main(["bench", "--quick", "--no-progress"]) == 2
    assert "no benchmarks/ folder found" in _one_error_line(capsys.readouterr().err)


def test_bench_without_scripts_is_a_user_error(tmp_path, capsys, monkeypatch):
    (tmp_path / "torch_manifold").mkdir()
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "common.py").write_text("")
    _search_only(monkeypatch, tmp_path)
    assert cli.main(["bench", "--no-progress"]) == 2
    assert "no bench_*.py scripts in" in _one_error_line(capsys.readouterr().err)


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


def test_python_dash_m_prints_help():
    ok = subprocess.run([sys.executable, "-m", "torch_manifold", "--help"], capture_output=True, text=True)
    assert ok.returncode == 0 and "demo" in ok.stdout and "bench" in ok.stdout


_READ_ONLY = """
import sys, os
from pathlib import Path
import torch_manifold.jit as jit
blocked = [Path(jit.__file__).resolve().parent, jit._user_cache()]
blocked += [] if sys.argv[1] == "tmp" else [Path(os.environ["TMPDIR"])]
jit._writable = lambda folder: not any(folder == b or b in folder.parents for b in blocked)
import torch
from torch_manifold import ManifoldGP
X = torch.stack((torch.linspace(0, 1, 12, dtype=torch.float64),) * 3, -1)
gp = ManifoldGP.fit(X, lengthscale=0.2)
print(jit.cache_location(), jit.numba_available(), os.environ.get("NUMBA_CACHE_DIR"), float(gp.query(X[0]).phi) > 0.9)
"""


@pytest.mark.parametrize("writable", ["tmp", "nothing"])
def test_an_install_without_a_writable_package_directory_still_works(tmp_path, writable):
    """numba's cache moves to the temporary directory (or numba is switched off) with a one-line note."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "TORCH_MANIFOLD_NUMBA")}
    env["TMPDIR"] = str(tmp_path)
    proc = subprocess.run([sys.executable, "-c", _READ_ONLY, writable], capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    location, available, cache_dir, fitted = proc.stdout.split()
    notes = [line for line in proc.stderr.splitlines() if line.startswith("torch-manifold: note:")]
    assert len(notes) == 1 and fitted == "True", proc.stderr
    if writable == "tmp":
        assert location == cache_dir and Path(cache_dir).parent == tmp_path and available == "True"
        assert "not writable" in notes[0] and cache_dir in notes[0]
    else:
        assert location == "off" and available == "False" and "compiled loops are off" in notes[0]
