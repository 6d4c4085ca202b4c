"""The ``torch-manifold bench`` sub-command: the benchmark suite of a source checkout (:func:`run_bench`)."""
from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .common import CommandError, require


def find_benchmarks(roots: Sequence[Path | str] | None = None) -> Path | None:
    """The ``benchmarks/`` folder of a source checkout (a folder holding both ``benchmarks/*.py`` and
    ``torch_manifold/``), searched upwards from each of ``roots`` (default: the current folder, then
    the package's own location, which is inside the checkout for an editable install); ``None`` if
    none is inside a checkout."""
    paths = [Path.cwd(), Path(__file__).resolve().parent.parent] if roots is None else [Path(r) for r in roots]
    for root in paths:
        for d in [root.resolve(), *root.resolve().parents]:
            b = d / "benchmarks"
            if b.is_dir() and (d / "torch_manifold").is_dir() and any(b.glob("*.py")):
                return b
    return None


def _markdown(rows: list[dict]) -> str:
    if not rows:
        return "(no rows)"
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r.get(k, "")) for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def _run_scripts(bench: Path, quick: bool, progress: bool) -> int:
    """Each ``bench_*.py`` of ``bench`` in turn; a failing script is reported and the others still run."""
    from tqdm.auto import tqdm

    scripts = sorted(bench.glob("bench_*.py"))
    if not scripts:
        raise CommandError(f"no bench_*.py scripts in {bench}")
    sys.path.insert(0, str(bench.parent))
    status = 0
    for path in tqdm(scripts, disable=not progress, unit="script", file=sys.stderr):
        module = importlib.import_module(f"benchmarks.{path.stem}")
        print(f"\n## {path.stem}\n", flush=True)
        try:
            if hasattr(module, "main"):  # the script's own tables (each main takes argv with --quick)
                module.main(["--quick"] if quick else [])
            else:
                print(_markdown(list(module.run(quick))))
        except Exception as exc:  # report and go on with the other scripts
            print(f"failed: {type(exc).__name__}: {exc}")
            status = 1
    return status


def run_bench(quick: bool = False, progress: bool = True, roots: Sequence[Path | str] | None = None) -> int:
    """Run the checkout's benchmark suite; returns an exit status (1 when a script failed).

    ``python -m benchmarks [--quick]`` when the suite has a runner (``benchmarks/__main__.py``),
    else each ``benchmarks/bench_*.py`` in turn: its ``main(["--quick"])`` (or ``main([])``), or
    for a script without ``main`` its ``run(quick)`` rows as a markdown table.

    Raises:
        CommandError: no ``benchmarks/`` folder of a source checkout is found from ``roots``, or it has
            neither a runner nor ``bench_*.py`` scripts.
    """
    bench = find_benchmarks(roots)
    if bench is None:
        raise CommandError("no benchmarks/ folder found: the benchmarks ship with the source checkout, not the "
                           "installed package; run this command from a clone of the repository")
    if (bench / "__main__.py").is_file():
        cmd = [sys.executable, "-m", "benchmarks"] + (["--quick"] if quick else [])
        return subprocess.call(cmd, cwd=bench.parent)
    require("tqdm", extra="viz")
    return _run_scripts(bench, quick, progress)


def register(sub: Any) -> None:
    """Add ``bench`` to the sub-command parsers ``sub``."""
    bench = sub.add_parser("bench", help="run the benchmark suite of a source checkout")
    bench.add_argument("--quick", action="store_true", help="a few seconds per benchmark")
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    return run_bench(quick=args.quick, progress=not args.no_progress)
