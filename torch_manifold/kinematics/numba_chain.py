"""The compiled twin of :class:`~torch_manifold.kinematics.NumpyChain` (numba, the ``[fast]`` extra).

The numpy chain costs a few dozen array calls per batch (about 50 us at one Panda row, 150 us at 64), nearly all
of it call overhead; the same recursion as a loop compiled by numba costs about 0.4 us per row
(``benchmarks/bench_kinematics.py``). The numpy chain stays the reference twin (tests hold the two equal to
round-off) and the path without numba; ``TORCH_MANIFOLD_NUMBA=0`` keeps numba out of a process
(:mod:`torch_manifold.jit`).
"""
from __future__ import annotations

import numpy as np

from ..jit import lazy_loop, numba_available
from .compiled import local_transform_terms
from .spec import ChainSpec

__all__ = ["NumbaChain", "numba_available"]

_fk_and_jacobian = lazy_loop("torch_manifold.compiled.kinematics", "fk_and_jacobian")
_joint_frames = lazy_loop("torch_manifold.compiled.kinematics", "joint_frames")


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
        return _fk_and_jacobian()(np.ascontiguousarray(q, dtype=np.float64), *self.arrays)

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """World transforms ``(B, k + 2, 4, 4)`` of the base, each moving joint and the end link of float64
        ``q (B, n)``, as :meth:`NumpyChain.joint_frames <torch_manifold.kinematics.NumpyChain.joint_frames>`."""
        return _joint_frames()(np.ascontiguousarray(q, dtype=np.float64), *self.arrays)
