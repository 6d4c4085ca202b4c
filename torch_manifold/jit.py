"""Whether the compiled twins (numba, the ``[fast]`` extra) may run, their lazy import, and :func:`leaf`, the
decorator of their helpers that allocate nothing.

Every compiled loop of the library lives in :mod:`torch_manifold.compiled` (one module per concern) and is
imported on first use (the import compiles it, or loads the machine code cached by an earlier process). Set
``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process: the numpy twins then serve every call. This module
imports numba only inside :func:`leaf`, which only the compiled modules call.

Where the machine code is cached (:func:`cache_location`, decided once, before the first compiled module is
imported): ``NUMBA_CACHE_DIR`` when set; else numba's own choice, the ``__pycache__`` beside each module, when the
package directory is writable, or its user-wide cache; else a folder under the system's temporary directory; and
when nothing is writable numba is switched off for the process (the numpy and torch twins serve every call). The
last two print a one-line note on stderr. ``torch-manifold warmup`` (:mod:`torch_manifold.warmup`) compiles the
loops once per install, so that no user call pays for it.
"""
from __future__ import annotations

import functools
import importlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable


@functools.cache
def _numba_installed() -> bool:
    return importlib.util.find_spec("numba") is not None


def numba_available() -> bool:
    """Whether numba is installed (looked up once, without importing it) and not switched off by
    ``TORCH_MANIFOLD_NUMBA=0`` (read at every call), nor by :func:`cache_location` finding no writable cache."""
    if os.environ.get("TORCH_MANIFOLD_NUMBA", "1") == "0" or not _numba_installed():
        return False
    return cache_location() != "off"


def _writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (made if missing)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError:
        return False
    return True


def _user_cache() -> Path:
    """numba's user-wide cache folder (its ``appdirs`` rule on Linux and macOS; ``~/.cache`` elsewhere)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "numba"


@functools.cache
def cache_location() -> str:
    """Where the compiled loops' machine code is cached (a folder), or ``"off"``: see the module docstring.

    Decided once per process, before numba is imported (an unwritable choice would make numba refuse to build
    the loops); sets ``NUMBA_CACHE_DIR`` or ``TORCH_MANIFOLD_NUMBA=0`` for the fallbacks."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return given
    package = Path(__file__).resolve().parent
    if _writable(package / "__pycache__"):
        return str(package)
    if _writable(_user_cache()):
        return str(_user_cache())
    fallback = Path(tempfile.gettempdir()) / f"torch_manifold-numba-{os.getuid() if hasattr(os, 'getuid') else 0}"
    if _writable(fallback):
        os.environ["NUMBA_CACHE_DIR"] = str(fallback)
        print(f"torch-manifold: note: package directory not writable; numba's cache is in {fallback}", file=sys.stderr)
        return str(fallback)
    os.environ["TORCH_MANIFOLD_NUMBA"] = "0"
    print("torch-manifold: note: no writable folder for numba's cache; compiled loops are off (numpy/torch twins "
          "serve every call)", file=sys.stderr)
    return "off"


def lazy_loop(module: str, name: str) -> Callable[[], Any]:
    """``() -> module.name`` (``module`` absolute, e.g. ``"torch_manifold.compiled.linalg"``), imported on
    the first call and remembered."""
    found: list = []

    def get() -> Any:
        if not found:
            cache_location()
            found.append(getattr(importlib.import_module(module), name))
        return found[0]

    return get


LEAVES: list[Any] = []  # every dispatcher built by leaf(), for the tests that hold them to its contract


def leaf(**options: Any) -> Callable[[Callable], Any]:
    """``numba.njit(cache=True, **options)`` for a compiled helper that allocates no array and returns none: its
    machine code is built without reference counting (numba's ``_nrt=False``) where this numba offers that option.

    Every call of a numba function that is not inlined increments and decrements, atomically, the reference count of
    each array argument it indexes or passes on; the walk's helpers are nested a few levels deep with 10-40 arrays
    each, and those atomic operations were 73 % of a walker step's time (perf, this host). A helper that allocates
    nothing and hands no array back needs none of them: its caller holds every array for the duration of the call.
    A leaf that allocated would not compile; one that returned an array would hand back a reference nobody counted,
    which ``tests/test_jit_leaf.py`` rules out for every leaf (its return types, the runtime's allocation counts).
    """
    cache_location()
    from numba import njit
    from numba.core.options import DefaultOptions

    flags: dict[str, Any] = dict(cache=True, **options)
    if hasattr(DefaultOptions, "_nrt"):
        flags["_nrt"] = False
    compile_ = njit(**flags)

    def decorate(fn: Callable) -> Any:
        dispatcher = compile_(fn)
        LEAVES.append(dispatcher)
        return dispatcher

    return decorate
