"""Whether the compiled twins (numba, the ``[fast]`` extra) may run, and their lazy import.

Every compiled loop of the library lives in a private ``_numba_*`` module beside its plain numpy twin and is
imported on first use (the import compiles it, or loads the machine code cached by an earlier process). Set
``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process: the numpy twins then serve every call.
"""
from __future__ import annotations

import functools
import importlib
import importlib.util
import os
from typing import Any, Callable


@functools.cache
def _numba_installed() -> bool:
    return importlib.util.find_spec("numba") is not None


def numba_available() -> bool:
    """Whether numba is installed (looked up once, without importing it) and not switched off by
    ``TORCH_MANIFOLD_NUMBA=0`` (read at every call)."""
    return os.environ.get("TORCH_MANIFOLD_NUMBA", "1") != "0" and _numba_installed()


def lazy_loop(module: str, name: str) -> Callable[[], Any]:
    """``() -> module.name`` (``module`` absolute, e.g. ``"torch_manifold.solvers._numba_linalg"``), imported on
    the first call and remembered."""
    found: list = []

    def get() -> Any:
        if not found:
            found.append(getattr(importlib.import_module(module), name))
        return found[0]

    return get
