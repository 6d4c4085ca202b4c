"""Whether the compiled twins (numba, the ``[fast]`` extra) may run, and their lazy import.

Every compiled loop of the library lives in a private ``_numba_*`` module beside its plain numpy twin and is
imported on first use (the import compiles it, or loads the machine code cached by an earlier process). Set
``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process: the numpy twins then serve every call.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
from typing import Any, Callable


def numba_available() -> bool:
    """Whether numba is installed and not switched off by ``TORCH_MANIFOLD_NUMBA=0`` (checked without importing
    it)."""
    return os.environ.get("TORCH_MANIFOLD_NUMBA", "1") != "0" and importlib.util.find_spec("numba") is not None


def lazy_loop(module: str, name: str) -> Callable[[], Any]:
    """``() -> module.name`` (``module`` absolute, e.g. ``"torch_manifold.solvers._numba_linalg"``), imported on
    the first call and remembered."""
    found: list = []

    def get() -> Any:
        if not found:
            found.append(getattr(importlib.import_module(module), name))
        return found[0]

    return get
