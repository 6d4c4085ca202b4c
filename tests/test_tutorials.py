"""Every tutorial notebook runs, top to bottom, under the small settings (TM_TUTORIAL_QUICK=1).

The committed notebooks must also match their generator (tutorials/_build.py), so what is tested is
what readers see; each notebook ends with asserts on real quantities (residuals, distance error).
"""
import importlib.util
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
pytest.importorskip("nbclient")

TUTORIALS = Path(__file__).resolve().parents[1] / "tutorials"


def _builder():
    spec = importlib.util.spec_from_file_location("tutorial_build", TUTORIALS / "_build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


BUILD = _builder()


def _sources(nb):
    return [(c.cell_type, c.source) for c in nb.cells]


def test_every_notebook_is_committed_and_up_to_date():
    committed = sorted(p.name for p in TUTORIALS.glob("*.ipynb"))
    assert committed == sorted(BUILD.NOTEBOOKS)
    for name, cells in BUILD.NOTEBOOKS.items():
        on_disk = nbformat.read(TUTORIALS / name, as_version=4)
        assert _sources(on_disk) == _sources(BUILD.notebook(cells)), f"{name}: rebuild with tutorials/_build.py"
        outputs = [o for c in on_disk.cells if c.cell_type == "code" for o in c.outputs]
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{name} was committed without its figures"
        assert not any(o.output_type == "error" for o in outputs), f"{name} was committed with an error"


@pytest.mark.parametrize("name", sorted(BUILD.NOTEBOOKS))
def test_notebook_runs_under_quick_settings(name, monkeypatch):
    monkeypatch.setenv("TM_TUTORIAL_QUICK", "1")  # the kernel inherits the environment
    nb = BUILD.notebook(BUILD.NOTEBOOKS[name])
    BUILD.execute(nb, timeout=300)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    last = [c for c in nb.cells if c.cell_type == "code"][-1]
    assert "assert" in last.source  # the notebook ends by checking something
