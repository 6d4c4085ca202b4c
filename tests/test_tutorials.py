"""The tutorials: plain sources ``tutorials/NN_name.py`` (jupytext percent format) and the notebooks built from them.

- every source has a committed notebook whose cells equal the source's, executed, with figures, without errors;
- every source runs top to bottom as a plain script (``python tutorials/NN_name.py``) under the small settings
  (``TM_TUTORIAL_QUICK=1``), ends with asserts on real quantities, and uses no deprecated library name;
- the build (jupytext -> nbclient) turns a source into an executed notebook with its figures, and a failing
  source into a notebook that keeps its error, reported as failed.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")
pytest.importorskip("jupytext")

TUTORIALS = Path(__file__).resolve().parents[1] / "tutorials"


def _builder():
    spec = importlib.util.spec_from_file_location("tutorial_build", TUTORIALS / "_build.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


BUILD = _builder()
SOURCES = {p.stem: p for p in BUILD.sources()}
KERNEL_SMOKE = "05_custom_task"  # the quickest tutorial: the one also executed in a kernel by the build test


def _code_outputs(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]


def _has_figure(nb) -> bool:
    return any("image/png" in o.get("data", {}) for o in _code_outputs(nb))


def _errors(nb) -> list:
    return [o for o in _code_outputs(nb) if o.output_type == "error"]


def test_every_source_has_its_notebook_and_no_notebook_is_orphaned():
    assert len(SOURCES) >= 5
    assert sorted(p.stem for p in TUTORIALS.glob("*.ipynb")) == sorted(SOURCES)
    assert BUILD.stale() == []


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_committed_notebook_matches_its_source_and_was_executed(name):
    on_disk = nbformat.read(TUTORIALS / f"{name}.ipynb", as_version=4)
    assert BUILD.cells(on_disk) == BUILD.cells(BUILD.notebook(SOURCES[name])), (
        f"{name}.ipynb differs from {name}.py: rebuild with python tutorials/_build.py {name[:2]}")
    code = [c for c in on_disk.cells if c.cell_type == "code"]
    assert code and all(c.execution_count is not None for c in code), f"{name} was committed unexecuted"
    assert _has_figure(on_disk), f"{name} was committed without its figures"
    assert not _errors(on_disk), f"{name} was committed with an error"
    stderr = "".join(o.text for o in _code_outputs(on_disk) if o.output_type == "stream" and o.name == "stderr")
    assert "DeprecationWarning" not in stderr and "FutureWarning" not in stderr, f"{name} shows a deprecation"


@pytest.mark.parametrize("name", sorted(SOURCES))
def test_source_runs_as_a_script_under_quick_settings(name, tmp_path):
    last = [c for c in BUILD.notebook(SOURCES[name]).cells if c.cell_type == "code"][-1]
    assert "assert " in last.source, f"{name} must end by checking something"
    env = {**os.environ, "TM_TUTORIAL_QUICK": "1", "MPLBACKEND": "Agg"}
    # a deprecated name used by the tutorial itself (the warning points at the script, __main__) is an error
    cmd = [sys.executable, "-W", "error::DeprecationWarning:__main__", str(SOURCES[name])]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stderr[-4000:]}"
    assert proc.stdout.strip(), f"{name} printed nothing"


def test_build_executes_a_tutorial_into_a_notebook_with_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("TM_TUTORIAL_QUICK", "1")  # the kernel inherits the environment
    name = KERNEL_SMOKE if KERNEL_SMOKE in SOURCES else sorted(SOURCES)[0]
    written, failed = BUILD.build([name], out=tmp_path, timeout=300)
    assert written == [tmp_path / f"{name}.ipynb"]
    nb = nbformat.read(written[0], as_version=4)
    assert failed == [], [f"{e.ename}: {e.evalue}" for e in _errors(nb)]
    assert BUILD.cells(nb) == BUILD.cells(BUILD.notebook(SOURCES[name]))
    assert _has_figure(nb) and not _errors(nb)
    assert [c.id for c in nb.cells] == [f"cell-{k:02d}" for k in range(len(nb.cells))]  # stable across rebuilds


def test_build_keeps_the_error_of_a_failing_source_and_reports_it(tmp_path):
    folder = tmp_path / "src"
    folder.mkdir()
    (folder / "07_broken.py").write_text(
        "# %% [markdown]\n# # A broken tutorial\n\n"
        "# %%\n# %matplotlib inline\nfrom matplotlib.figure import Figure\n\n"
        "fig = Figure()\nfig.add_subplot().plot([0, 1], [1, 0])\nfig\n\n"
        "# %%\nassert 1 + 1 == 3, 'arithmetic'\n"
    )
    (folder / "notes.py").write_text("# %%\nraise SystemExit('not a tutorial')\n")  # no NN_ prefix: not built
    written, failed = BUILD.build(out=tmp_path / "out", folder=folder, timeout=120)
    assert written == failed == [tmp_path / "out" / "07_broken.ipynb"]
    nb = nbformat.read(written[0], as_version=4)
    assert [c.cell_type for c in nb.cells] == ["markdown", "code", "code"]
    assert nb.cells[1].source.startswith("%matplotlib inline")  # the commented magic is a magic again
    assert _has_figure(nb)
    [error] = _errors(nb)
    assert error.ename == "AssertionError" and "arithmetic" in error.evalue


def test_check_names_a_stale_notebook(tmp_path):
    for name in ("01_a", "02_b"):
        (tmp_path / f"{name}.py").write_text(f"# %%\nprint('{name}')\n")
    BUILD.build(out=tmp_path, folder=tmp_path, run=False)
    assert BUILD.stale(tmp_path) == []
    (tmp_path / "02_b.py").write_text("# %%\nprint('changed')\n")
    (tmp_path / "03_c.py").write_text("# %%\nprint('new')\n")
    (tmp_path / "09_gone.ipynb").write_text((tmp_path / "01_a.ipynb").read_text())
    assert BUILD.stale(tmp_path) == [
        "09_gone.ipynb has no source 09_gone.py", "02_b.ipynb differs from 02_b.py", "03_c.ipynb is missing"]
