"""The task error of a ``ChainTask`` on numpy arrays, with batched kinematics on arrays: the numpy kernel that needs
no pinocchio.

:class:`ArrayLinearize` computes ``r, J`` of float64 ``q (B, n)`` for the kinds whose error runs on arrays
(position, orientation, pose; :attr:`NumpyEndError.batchable`): end poses and geometric Jacobians from
:class:`~torch_manifold.kinematics.numpy_chain.NumpyChain` (the torch chain's own kinematics from its batch-last
size on, where they are faster) and the error from :meth:`NumpyEndError.batch`. The pinocchio backend uses it
for its larger batches; without pinocchio it is the task's whole numpy kernel
(:meth:`ChainTask.numpy_kernel <torch_manifold.tasks.chain.ChainTask.numpy_kernel>`). Its first use checks the
array kinematics against the torch chain (a chain whose buffers were rounded by a float32 round trip no longer
matches the URDF's exact values), so answers never depend on the kernel. With numba installed, the same check
admits the compiled twin (:mod:`.fused_kernel`), which then serves every call; :meth:`ArrayLinearize.numpy_rows`
stays the plain numpy path.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ..errors import ManifoldError
from ..kinematics.compiled import WIDE_BATCH
from ..kinematics.numpy_chain import NumpyChain
from ..kinematics.spec import ChainSpec
from .end_error_numpy import NumpyEndError, PreparedTargets
from .fused_kernel import CompiledError, FusedLinearize, numba_available

Tensor = torch.Tensor

SELF_CHECK_TOL = 1e-9
"""Largest difference to the torch chain's kinematics at which a faster backend is used."""

_CACHED_TARGETS = 8  # targets whose constants are kept (least recently added dropped first)


def kinematics_gap(fk_and_jacobian: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                   reference: Callable[[Tensor], tuple[Tensor, Tensor]], n: int) -> float:
    """Largest difference of end poses and Jacobians between ``fk_and_jacobian`` (arrays) and ``reference`` (the
    torch chain) at three fixed configurations."""
    q = np.random.default_rng(0).uniform(-2.0, 2.0, size=(3, n))
    T, J = fk_and_jacobian(q)
    T_ref, J_ref = reference(torch.from_numpy(q))
    return max(float(np.abs(T - T_ref.numpy()).max()), float(np.abs(J - J_ref.numpy()).max()))


class PreparedCache:
    """Per-row constants of float64 targets ``(Bt, value_dim)`` (:meth:`NumpyEndError.prepare`), cached by value:
    the solvers pass one target many times, the planners the same rows of a family as fresh views (the key is the
    bytes, so neither identity nor an in-place change can return stale constants)."""

    def __init__(self, error: NumpyEndError) -> None:
        self._error = error
        self._targets: dict[tuple, PreparedTargets] = {}

    def __call__(self, target: np.ndarray) -> PreparedTargets:
        key = (target.shape, target.tobytes())
        prepared = self._targets.get(key)
        if prepared is None:
            prepared = self._error.prepare(target)
            if len(self._targets) >= _CACHED_TARGETS:
                self._targets.pop(next(iter(self._targets)))
            self._targets[key] = prepared
        return prepared

    def clear(self) -> None:
        self._targets = {}


class ArrayLinearize:
    """``r (B, m)`` and ``J (B, m, n)`` of float64 arrays for the :attr:`NumpyEndError.batchable` kinds.

    Args:
        spec: the chain; error: the task error of the task's kind and components (batchable);
        reference: the torch chain's ``fk_and_jacobian`` (the check, and the kinematics from ``WIDE_BATCH`` rows).
    """

    def __init__(self, spec: ChainSpec, error: NumpyEndError,
                 reference: Callable[[Tensor], tuple[Tensor, Tensor]]) -> None:
        if not error.batchable:
            raise ManifoldError(f"the {error.kind!r} task error has no array form")
        self.kinematics = NumpyChain(spec)
        self.prepared = PreparedCache(error)
        self._spec, self._error, self._reference = spec, error, reference
        self.failure: str | None = None  # why the arrays disagree with the torch chain, once checked
        self.fused: FusedLinearize | None = None  # the compiled twin, when numba is installed and it matches
        self._checked = False

    def ready(self) -> bool:
        """Whether the array kinematics match the torch chain (checked on the first call, then remembered); the
        compiled twin (:mod:`.fused_kernel`) is built and checked the same way when numba is installed."""
        if not self._checked:
            gap = kinematics_gap(self.kinematics.fk_and_jacobian, self._reference, self.kinematics.n)
            if gap > SELF_CHECK_TOL:
                self.failure = f"the array kinematics differ from the torch path by {gap:.1e}"
            elif numba_available():
                fused = FusedLinearize(self._spec, self._error)
                if kinematics_gap(fused.fk_and_jacobian, self._reference, self.kinematics.n) <= SELF_CHECK_TOL:
                    self.fused = fused
            self._checked = True
        return self.failure is None

    @property
    def engine(self) -> str:
        """``"numba"`` (the compiled twin serves the calls) or ``"numpy"``."""
        return "numba" if self.fused is not None else "numpy"

    def reset(self) -> None:
        """Check again on next use (after ``.to()``: the torch chain may have changed)."""
        self.failure, self.fused, self._checked = None, None, False
        self.prepared.clear()

    def rows(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """``r, J`` of contiguous float64 ``q (B, n)`` with prepared targets (the compiled twin at any batch when
        it is there)."""
        if self.fused is not None:
            return self.fused.rows(q, prepared)
        return self.numpy_rows(q, prepared)

    def numpy_rows(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rows` on numpy alone (the compiled twin's reference)."""
        if q.shape[0] < WIDE_BATCH:
            T, Jg = self.kinematics.fk_and_jacobian(q)
        else:
            T_ref, J_ref = self._reference(torch.from_numpy(q))
            T, Jg = T_ref.numpy(), J_ref.numpy()
        return self._error.batch(T, Jg, prepared)

    def compiled_error(self, target: np.ndarray) -> CompiledError | None:
        """The compiled twin's loop arguments for float64 ``target (1 or B, value_dim)`` (after :meth:`ready`),
        None when the numpy rows serve the calls (no numba, or its check failed)."""
        if self.fused is None or not numba_available():
            return None
        return self.fused.loop_arguments(self.prepared(np.asarray(target, dtype=np.float64)))

    def __call__(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``r, J`` of float64 arrays ``q (B, n)``, ``target (1 or B, value_dim)`` (after :meth:`ready`)."""
        prepared = self.prepared(np.asarray(target, dtype=np.float64))
        return self.rows(np.ascontiguousarray(q, dtype=np.float64), prepared)
