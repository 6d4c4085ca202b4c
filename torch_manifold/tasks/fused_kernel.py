"""The compiled twin of :meth:`ArrayLinearize.rows <torch_manifold.tasks.array_kernel.ArrayLinearize.rows>`:
kinematics and end-link error in one machine-code loop per row, when numba is installed (the ``[fast]`` extra).

The numpy kernel costs a few dozen array calls per batch, about 150 us at 64 Panda rows and 50 us at one,
nearly all of it call overhead; the same arithmetic as a loop compiled by numba costs about 0.4 us per row
(``benchmarks/bench_kinematics.py``). The numpy kernel stays the reference twin (tests hold the two equal to
round-off) and the path without numba. Set ``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process.
"""
from __future__ import annotations

import importlib.util
import os

import numpy as np

from ..kinematics.compiled import local_transform_terms
from ..kinematics.spec import ChainSpec
from .end_error_numpy import NumpyEndError, PreparedTargets

_NO_ROWS = np.zeros((0, 3))
_LOOPS = None  # the compiled module, imported on first use
_NO_READERS = np.zeros((0, 4, 4))


def numba_available() -> bool:
    """Whether numba is installed and not switched off by ``TORCH_MANIFOLD_NUMBA=0`` (checked without importing
    it)."""
    return os.environ.get("TORCH_MANIFOLD_NUMBA", "1") != "0" and importlib.util.find_spec("numba") is not None


def _compiled():
    """:mod:`._fused_numba` (its import compiles the loops, or loads their cached machine code)."""
    global _LOOPS
    if _LOOPS is None:
        from . import _fused_numba

        _LOOPS = _fused_numba
    return _LOOPS


class FusedLinearize:
    """``r (B, m)`` and ``J (B, m, n)`` of float64 arrays, the kinematics of ``spec`` and the task error ``error``
    (a :attr:`NumpyEndError.batchable` kind) compiled together; :meth:`fk_and_jacobian` is its kinematics alone
    (the first-use check against the torch chain)."""

    def __init__(self, spec: ChainSpec, error: NumpyEndError) -> None:
        revolute = np.array([t == "revolute" for t in spec.joint_types])
        _, _, origins, tail = local_transform_terms(spec, revolute)
        self._chain = (np.ascontiguousarray(origins, dtype=np.float64), revolute,
                       np.asarray(spec.variable, dtype=np.int64), np.asarray(spec.multiplier, dtype=np.float64),
                       np.asarray(spec.offset, dtype=np.float64), np.ascontiguousarray(tail, dtype=np.float64))
        self._position = error.kind in ("position", "pose")
        self._orientation = error.kind in ("orientation", "pose")
        count = (3 if self._position else 0) + (3 if self._orientation else 0)
        self._rows = None if error.rows == list(range(count)) else np.asarray(error.rows, dtype=np.int64)

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End poses ``(B, 4, 4)`` and geometric Jacobians ``(B, 6, n)`` of float64 ``q (B, n)``."""
        return _compiled().fk_and_jacobian(np.ascontiguousarray(q, dtype=np.float64), *self._chain)

    def rows(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """``r (B, m)``, ``J (B, m, n)`` of contiguous float64 ``q (B, n)`` with targets prepared by
        :meth:`NumpyEndError.prepare` (1 or B rows)."""
        readers = _NO_READERS if prepared.readers is None else prepared.readers
        p_star = _NO_ROWS if prepared.p_star is None else prepared.p_star
        r, J = _compiled().end_error_rows(q, *self._chain, self._position, self._orientation, readers, p_star)
        if self._rows is None:
            return r, J
        return r[:, self._rows], J[:, self._rows]
