"""Whether the compiled twins (numba, the ``[fast]`` extra) may run, their lazy import, and :func:`leaf`, the
decorator of their helpers that allocate nothing.

Every compiled loop of the library lives in a private ``_numba_*`` module beside its plain numpy twin and is
imported on first use (the import compiles it, or loads the machine code cached by an earlier process). Set
``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process: the numpy twins then serve every call. This module
imports numba only inside :func:`leaf`, which only the ``_numba_*`` modules call.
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
