"""Build the executed tutorial notebooks from their sources, ``tutorials/NN_name.py``.

    python tutorials/_build.py                  # every tutorial, full settings -> tutorials/NN_name.ipynb
    python tutorials/_build.py 02 04            # only some (file-name prefixes)
    TM_TUTORIAL_QUICK=1 python tutorials/_build.py --out /tmp/nb   # the small settings the tests use
    python tutorials/_build.py --check          # name the committed notebooks that no longer match their source

A source is a plain Python script in jupytext's percent format: ``# %%`` opens a code cell,
``# %% [markdown]`` a Markdown cell (its lines commented with ``# ``), and ``# %matplotlib inline``
is a magic in the notebook and a comment in the script. Run one directly (``python
tutorials/01_planar_arm.py``) or turn it into a notebook here (jupytext reads it, nbclient executes
it in a fresh ``python3`` kernel, so the notebook keeps its outputs and figures).

Adding a tutorial: write ``tutorials/NN_name.py`` (set ``QUICK`` from ``TM_TUTORIAL_QUICK=1`` for
small settings, end with asserts on real quantities), run ``python tutorials/_build.py NN`` and commit
both files; ``tests/test_tutorials.py`` finds it by its name.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
#: tutorial sources: two digits, an underscore, a name (``01_planar_arm.py``)
PATTERN = "[0-9][0-9]_*.py"
KERNELSPEC = {"name": "python3", "display_name": "Python 3", "language": "python"}


def sources(names: Sequence[str] | None = None, folder: Path = HERE) -> list[Path]:
    """The tutorial sources of ``folder`` in order; with ``names``, only those whose file name starts with one."""
    found = sorted(folder.glob(PATTERN))
    if names:
        found = [p for p in found if any(p.name.startswith(n) for n in names)]
    return found


def notebook(source: Path) -> Any:
    """The unexecuted notebook of one source: its cells, a ``python3`` kernelspec and stable cell ids."""
    import jupytext

    nb = jupytext.read(source, fmt="py:percent")
    nb.metadata = {"kernelspec": dict(KERNELSPEC)}
    for k, cell in enumerate(nb.cells):
        cell.id = f"cell-{k:02d}"  # a rebuild changes the outputs, not every cell's id
    return nb


def cells(nb: Any) -> list[tuple[str, str]]:
    """``(cell_type, source)`` of every cell: what must agree between a source and its notebook."""
    return [(c.cell_type, c.source) for c in nb.cells]


def execute(nb: Any, timeout: int = 600, cwd: Path = HERE) -> Any:
    """Run every cell of ``nb`` in a fresh ``python3`` kernel (outputs are stored in ``nb``, which is returned).

    Raises ``nbclient.exceptions.CellExecutionError`` at the first failing cell, whose error is kept in its outputs.
    """
    from nbclient import NotebookClient

    client = NotebookClient(nb, kernel_name="python3", timeout=timeout, record_timing=False,
                            resources={"metadata": {"path": str(cwd)}})
    client.execute()
    return nb


def build(names: Sequence[str] | None = None, out: Path = HERE, run: bool = True, folder: Path = HERE,
          timeout: int = 600) -> tuple[list[Path], list[Path]]:
    """Write (and by default execute) the selected tutorials of ``folder`` as notebooks into ``out``.

    A notebook that fails is still written, with the error in its outputs, and the build goes on.
    Returns ``(written, failed)`` notebook paths.
    """
    import nbformat
    from nbclient.exceptions import CellExecutionError

    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    failed: list[Path] = []
    for source in sources(names, folder):
        nb = notebook(source)
        path = out / f"{source.stem}.ipynb"
        t0 = time.perf_counter()
        status = "written"
        try:
            if run:
                execute(nb, timeout=timeout, cwd=folder)
                status = "executed"
        except CellExecutionError:
            failed.append(path)
            status = "FAILED (the error is in the notebook)"
        finally:
            nbformat.write(nb, path)
        print(f"{path}  {status}  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
        written.append(path)
    return written, failed


def stale(folder: Path = HERE) -> list[str]:
    """Notebooks of ``folder`` that are missing, orphaned or whose cells differ from their source."""
    import nbformat

    problems = []
    expected = {p.stem for p in sources(folder=folder)}
    for name in sorted({p.stem for p in folder.glob("*.ipynb")} - expected):
        problems.append(f"{name}.ipynb has no source {name}.py")
    for source in sources(folder=folder):
        path = source.with_suffix(".ipynb")
        if not path.is_file():
            problems.append(f"{path.name} is missing")
        elif cells(nbformat.read(path, as_version=4)) != cells(notebook(source)):
            problems.append(f"{path.name} differs from {source.name}")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: build the named tutorials (default: all), or ``--check`` the committed ones."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="tutorial prefixes, e.g. 01 03 (default: all)")
    parser.add_argument("--out", type=Path, default=HERE, help="output folder (default: tutorials/)")
    parser.add_argument("--no-execute", action="store_true", help="write the notebooks without outputs")
    parser.add_argument("--check", action="store_true", help="only compare the committed notebooks with their sources")
    args = parser.parse_args(argv)
    if args.check:
        problems = stale()
        for line in problems:
            print(line, file=sys.stderr)
        return 1 if problems else 0
    if not sources(args.names):
        parser.error(f"no tutorial in {HERE} matches {args.names}")
    _, failed = build(args.names, args.out, run=not args.no_execute)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
