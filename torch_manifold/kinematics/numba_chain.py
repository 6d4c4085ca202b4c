"""The compiled twin of :class:`~torch_manifold.kinematics.NumpyChain` (numba, the ``[fast]`` extra).

The numpy chain costs a few dozen array calls per batch (about 50 us at one Panda row, 150 us at 64), nearly all
of it call overhead; the same recursion as a loop compiled by numba costs about 0.4 us per row
(``benchmarks/bench_kinematics.py``). The numpy chain stays the reference twin (tests hold the two equal to
round-off) and the path without numba; ``TORCH_MANIFOLD_NUMBA=0`` keeps numba out of a process.
"""
from __future__ import annotations

import importlib.util
import os

import numpy as np

from .compiled import local_transform_terms
from .spec import ChainSpec

_LOOPS = None  # the compiled module, imported on first use


def numba_available() -> bool:
    """Whether numba is installed and not switched off by ``TORCH_MANIFOLD_NUMBA=0`` (checked without importing
    it)."""
    return os.environ.get("TORCH_MANIFOLD_NUMBA", "1") != "0" and importlib.util.find_spec("numba") is not None


def compiled_loops():
    """:mod:`._numba_loops` (its import compiles the loops, or loads their cached machine code)."""
    global _LOOPS
    if _LOOPS is None:
        from . import _numba_loops

        _LOOPS = _numba_loops
    return _LOOPS


class NumbaChain:
    """End poses, geometric Jacobians and joint frames of a serial chain on float64 arrays, compiled.

    Args:
        spec: the chain (as read by :func:`~torch_manifold.kinematics.spec_from_urdf`).

    Attributes: ``n``; ``arrays``, the chain as the loops take it (origins ``O'_j (k, 4, 4)``, revolute flags,
    variable indices, multipliers, offsets, tail ``(4, 4)``).
    """

    def __init__(self, spec: ChainSpec) -> None:
        revolute = np.array([t == "revolute" for t in spec.joint_types])
        _, _, origins, tail = local_transform_terms(spec, revolute)
        self.n = spec.n
        self.arrays = (np.ascontiguousarray(origins, dtype=np.float64), revolute,
                       np.asarray(spec.variable, dtype=np.int64), np.asarray(spec.multiplier, dtype=np.float64),
                       np.asarray(spec.offset, dtype=np.float64), np.ascontiguousarray(tail, dtype=np.float64))

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End pose ``(B, 4, 4)`` and geometric Jacobian ``(B, 6, n)`` of float64 ``q (B, n)``."""
        return compiled_loops().fk_and_jacobian(np.ascontiguousarray(q, dtype=np.float64), *self.arrays)

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms ``(B, k + 2, 4, 4)`` of the base, each moving joint and the end link of float64
        ``q (B, n)``, as :meth:`NumpyChain.joint_frames <torch_manifold.kinematics.NumpyChain.joint_frames>`."""
        return compiled_loops().joint_frames(np.ascontiguousarray(q, dtype=np.float64), *self.arrays)
