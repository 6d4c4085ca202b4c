"""The compiled twin of :meth:`ArrayLinearize.rows <torch_manifold.tasks.array_kernel.ArrayLinearize.rows>`:
kinematics and end-link error in one machine-code loop per row, when numba is installed (the ``[fast]`` extra).

The numpy kernel costs a few dozen array calls per batch, about 130 us at one Panda row and 460 us at 64, nearly
all of it call overhead; the same arithmetic as a loop compiled by numba costs 5 and 48 us
(``benchmarks/bench_kinematics.py``). The numpy kernel stays the reference twin (tests hold the two equal to
round-off) and the path without numba. Set ``TORCH_MANIFOLD_NUMBA=0`` to keep numba out of a process.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import ManifoldError
from ..jit import lazy_loop, numba_available
from ..kinematics.numba_chain import NumbaChain
from ..kinematics.spec import ChainSpec
from .end_error_numpy import NumpyEndError, PreparedTargets

__all__ = ["CompiledError", "FusedLinearize", "numba_available"]

_NO_ROWS = np.zeros((0, 3))
_NO_READERS = np.zeros((0, 4, 4))
_error_loop = lazy_loop("torch_manifold.compiled.task_error", "end_error_rows")


class CompiledError(NamedTuple):
    """What a compiled loop needs to evaluate a task's rows itself (the arguments of
    :func:`~torch_manifold.compiled.task_error.error_row`): the chain's arrays, which error parts are on, the
    prepared targets (``readers (1 or B, 4, 4)``, ``p_star (1 or B, 3)``, either empty when its part is off) and
    the residual rows kept (``rows (m,)`` int64 of the full error)."""

    chain: tuple
    position: bool
    orientation: bool
    readers: np.ndarray
    p_star: np.ndarray
    rows: np.ndarray


class FusedLinearize:
    """``r (B, m)`` and ``J (B, m, n)`` of float64 arrays, the kinematics of ``spec`` and the task error ``error``
    (a kind with :attr:`~torch_manifold.tasks.kinds.EndKind.compiled` flags, which the loop takes) compiled
    together; :attr:`kinematics` is the compiled chain alone (the first-use check against the torch chain)."""

    def __init__(self, spec: ChainSpec, error: NumpyEndError) -> None:
        self.kinematics = NumbaChain(spec)
        flags = error.end_kind.compiled  # the kind supplies the kernels' flags
        if flags is None:
            raise ManifoldError(f"kind {error.kind!r} has no compiled form")
        self._position, self._orientation = flags
        count = (3 if self._position else 0) + (3 if self._orientation else 0)
        self._rows = None if error.rows == list(range(count)) else np.asarray(error.rows, dtype=np.int64)
        self._all_rows = np.arange(count, dtype=np.int64)

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End poses ``(B, 4, 4)`` and geometric Jacobians ``(B, 6, n)`` of float64 ``q (B, n)``."""
        return self.kinematics.fk_and_jacobian(q)

    def rows(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """``r (B, m)``, ``J (B, m, n)`` of contiguous float64 ``q (B, n)`` with targets prepared by
        :meth:`NumpyEndError.prepare` (1 or B rows)."""
        readers = _NO_READERS if prepared.readers is None else prepared.readers
        p_star = _NO_ROWS if prepared.p_star is None else prepared.p_star
        r, J = _error_loop()(q, *self.kinematics.arrays, self._position, self._orientation, readers, p_star)
        if self._rows is None:
            return r, J
        return r[:, self._rows], J[:, self._rows]

    def loop_arguments(self, prepared: PreparedTargets) -> CompiledError:
        """The :class:`CompiledError` of targets prepared by :meth:`NumpyEndError.prepare`."""
        return CompiledError(self.kinematics.arrays, self._position, self._orientation,
                             _NO_READERS if prepared.readers is None else prepared.readers,
                             _NO_ROWS if prepared.p_star is None else prepared.p_star,
                             self._all_rows if self._rows is None else self._rows)
