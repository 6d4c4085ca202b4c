"""The small-batch fast path of ``ChainTask.linearize``: pinocchio kinematics and the task error in numpy.

At a batch of one, the torch path costs tens of kernel launches for a few hundred flops.
:class:`PinocchioLinearize` instead computes each row's pose and frame Jacobian with pinocchio
(:class:`~torch_manifold.kinematics.pinocchio_chain.PinocchioChain`) and its task error with
:class:`~torch_manifold.tasks.end_error_numpy.NumpyEndError`, and returns torch tensors of the same
shapes, dtype and values (to round-off) as the torch path, which stays the reference twin. From
:data:`BATCHED_ERROR_ROWS` rows on, the position and orientation kinds take the whole batch at once
instead: kinematics on arrays (:class:`~torch_manifold.kinematics.numpy_chain.NumpyChain`) and the
error on arrays, which costs less than a loop over pinocchio there; with numba installed and ``backend="auto"``,
the compiled twin of that array kernel (:mod:`torch_manifold.tasks.fused_kernel`) takes every batch of those
kinds, any size, instead.

It takes a call only when nothing the torch path offers is needed (:meth:`PinocchioLinearize.accepts`):
CPU float64 tensors that do not require grad, outside ``torch.func`` transforms and forward-mode
AD, a batch between 1 and ``max_batch``. On its first call it builds the pinocchio model and checks
its kinematics against the torch chain at a few configurations; a URDF that pinocchio reads
differently (or cannot read) disables it for good, so answers never depend on the backend.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch
import torch.autograd.forward_ad as _forward_ad

from ..arrays import plain_float64 as _plain
from ..errors import ManifoldError
from ..kinematics.pinocchio_chain import PinocchioChain, pinocchio_available
from ..kinematics.spec import ChainSpec
from .array_kernel import SELF_CHECK_TOL, ArrayLinearize, PreparedCache, kinematics_gap
from .end_error_numpy import NumpyEndError, PreparedTargets
from .fused_kernel import CompiledError

Tensor = torch.Tensor

PINOCCHIO_MAX_BATCH = 96
"""Largest batch that ``backend="auto"`` sends to pinocchio (above it the batched torch path is faster;
measured in ``benchmarks/bench_kinematics.py``)."""

BATCHED_ERROR_ROWS = 12
"""From this many rows on, the position and orientation kinds run on arrays (batched kinematics and task error)
rather than row by row through pinocchio (``benchmarks/bench_kinematics.py``)."""

def small_batch_eligible(q: Tensor, target: Tensor, max_batch: int | None) -> bool:
    """Whether a ``linearize`` call may skip torch: plain CPU float64 ``q`` and ``target`` (no grad, no
    ``torch.func`` wrapper, no forward-mode AD level open) and ``1 <= B <= max_batch``."""
    if not _plain(q) or not _plain(target) or _forward_ad._current_level >= 0:
        return False
    B = q.shape[0]
    return B >= 1 and (max_batch is None or B <= max_batch)


class PinocchioLinearize:
    """``(q (B, n), target (1 or B, value_dim)) -> (r (B, m), J (B, m, n))`` through pinocchio.

    Args:
        urdf_text, spec: the URDF and the chain read from it.
        error: the numpy task error of the task's kind and components.
        reference: the torch path's ``fk_and_jacobian`` (the first-call check).
        max_batch: largest batch taken (``None``: any).
        arrays: the array kernel of the same task for the batches of :data:`BATCHED_ERROR_ROWS` rows and more
            (None: the kind has no array error, every batch runs row by row).
        prefer_compiled: when the array kernel has its compiled twin (numba), send it every batch, of any size,
            instead of pinocchio's rows (``backend="auto"``; ``"pinocchio"`` keeps pinocchio's rows).
    """

    def __init__(self, urdf_text: str, spec: ChainSpec, error: NumpyEndError,
                 reference: Callable[[Tensor], tuple[Tensor, Tensor]], max_batch: int | None,
                 arrays: ArrayLinearize | None, prefer_compiled: bool = False) -> None:
        self._urdf_text, self._spec, self._error = urdf_text, spec, error
        self._reference = reference
        self._arrays = arrays
        self._prefer_compiled = prefer_compiled
        self._prepared = PreparedCache(error)
        self._last_target: tuple = (None, None, None)  # (checked target tensor, its version, prepared constants)
        self._n = spec.n
        self.max_batch = max_batch
        self.failure: str | None = None  # why the backend is off, once it is
        self._chain: PinocchioChain | None = None

    # ------------------------------------------------------------------ lifecycle
    def build(self) -> None:
        """Build the pinocchio model and check it against the torch path; raises ManifoldError on failure."""
        chain = PinocchioChain(self._urdf_text, self._spec)
        gap = kinematics_gap(chain.fk_and_jacobian, self._reference, self._spec.n)
        if gap > SELF_CHECK_TOL:
            raise ManifoldError(f"pinocchio's kinematics of this URDF differ from the torch path by {gap:.1e}")
        if self._arrays is not None and not self._arrays.ready():
            raise ManifoldError(str(self._arrays.failure))
        self._chain = chain

    def reset(self) -> None:
        """Forget the built model (after ``.to()``: the torch reference may have changed)."""
        self._chain, self.failure = None, None
        self._prepared.clear()
        self._last_target = (None, None, None)
        if self._arrays is not None:
            self._arrays.reset()

    def __getstate__(self) -> dict:  # pinocchio objects are rebuilt on first use after copy/pickle
        state = self.__dict__.copy()
        state.update(_chain=None, _prepared=PreparedCache(self._error), _last_target=(None, None, None))
        return state

    # ------------------------------------------------------------------ dispatch
    def ready(self) -> bool:
        """Whether the backend can serve this task (builds the model on first use; False once it failed)."""
        if self.failure is not None:
            return False
        if self._chain is None:
            try:
                self.build()
            except (ManifoldError, ImportError) as err:
                self.failure = str(err)
                return False
        return True

    @property
    def compiled(self) -> bool:
        """Whether the compiled array kernel takes every call (after :meth:`ready`; see ``prefer_compiled``)."""
        arrays = self._arrays
        return self._prefer_compiled and arrays is not None and arrays.fused is not None

    def _limit(self) -> int | None:
        """The largest batch taken (none for the compiled kernel)."""
        return None if self.compiled else self.max_batch

    @property
    def error_batchable(self) -> bool:
        """Whether the task error runs on arrays for this kind (:attr:`NumpyEndError.batchable`)."""
        return self._error.batchable

    def accepts(self, q: Tensor, target: Tensor) -> bool:
        """Whether this call can skip torch: pinocchio's rows or, with numba and ``backend="auto"``, the compiled
        array kernel (see the module docstring)."""
        if not small_batch_eligible(q, target, None):
            return False
        if self._chain is None and not self.ready():  # a built model means no failure (reset() unbuilds)
            return False
        limit = self._limit()
        return limit is None or q.shape[0] <= limit

    def rows_of(self, q) -> np.ndarray | None:
        """``q`` as a float64 array ``(B, n)`` when it is one configuration ``(n,)`` or a batch ``(B, n)`` this
        backend takes (plain, see :func:`small_batch_eligible`) and finite, else None: the general path then checks
        it and raises its usual errors."""
        if not isinstance(q, Tensor) or not _plain(q) or _forward_ad._current_level >= 0:
            return None
        shape, n = q.shape, self._n
        if self._chain is None and not self.ready():
            return None
        limit = self._limit()
        if not (shape == (n,) or (len(shape) == 2 and shape[1] == n and 1 <= shape[0] <= (limit or shape[0]))):
            return None
        q_np = q.numpy().reshape(-1, n)
        # finite entries have a finite sum (an overflowing sum only sends the call to the general path)
        return q_np if math.isfinite(sum(q_np.ravel().tolist())) else None

    def linearize_checked(self, q: np.ndarray, target: Tensor) -> tuple[np.ndarray, np.ndarray] | None:
        """``r (B, m)`` and ``J (B, m, n)`` of rows from :meth:`rows_of` with a checked target ``(1 or B,
        value_dim)``, or None when the target needs the torch path (it requires grad)."""
        if not _plain(target):
            return None
        return self._linearize(q, self._constants(target))

    def _constants(self, target: Tensor) -> PreparedTargets:
        """The prepared constants of a plain checked target tensor: those of the last call when it is the same
        tensor, unchanged (by identity and version), else from the by-value cache."""
        last = self._last_target
        if last[0] is target and not target.is_inference() and last[1] == target._version:
            return last[2]
        prepared = self._prepared(target.numpy())
        if not target.is_inference():  # inference tensors have no version counter: the by-value cache serves them
            self._last_target = (target, target._version, prepared)
        return prepared

    def _linearize(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """``r (B, m)`` and ``J (B, m, n)`` of float64 ``q (B, n)``: pinocchio row by row below
        :data:`BATCHED_ERROR_ROWS` rows (and for the kinds without an array error), else batched kinematics
        and the task error on arrays (:class:`~torch_manifold.tasks.array_kernel.ArrayLinearize`; with numba,
        its compiled twin takes every batch)."""
        arrays = self._arrays
        if arrays is None or (q.shape[0] < BATCHED_ERROR_ROWS and not self.compiled):
            return self._linearize_rows(q, prepared)
        return arrays.rows(q, prepared)

    def _linearize_rows(self, q: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """The pinocchio loop: ``r (B, m)`` and ``J (B, m, n)`` of ``q (B, n)``, one row at a time."""
        chain, error = self._chain, self._error
        assert chain is not None, "the model is built by ready() / accepts()"
        q_pin, frame = chain.configurations(q), chain.frame
        r, J = np.empty((q.shape[0], len(error.rows))), np.empty((q.shape[0], len(error.rows), chain.n))
        const = prepared.rows
        row, one = error.row, const[0] if len(const) == 1 else None
        for i in range(q.shape[0]):
            H1, J1 = frame(q_pin[i])
            r[i], A1 = row(H1, const[i] if one is None else one)
            np.dot(A1, J1, out=J[i])
        return r, J

    def __call__(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """``r (B, m)``, ``J (B, m, n)`` of a call :meth:`accepts` took."""
        assert self._chain is not None, "call accepts() first"
        r, J = self._linearize(q.numpy(), self._constants(target))
        return torch.from_numpy(r), torch.from_numpy(J)

    def compiled_error(self, target: np.ndarray) -> CompiledError | None:
        """The compiled array kernel's loop arguments for float64 ``target (1 or B, value_dim)`` when it takes every
        call (:attr:`compiled`), else None."""
        arrays = self._arrays
        return arrays.compiled_error(target) if self.compiled and arrays is not None else None

    def linearize_numpy(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The same on float64 numpy arrays ``q (B, n)``, ``target (1 or B, value_dim)`` (after :meth:`ready`), any
        batch for the :attr:`error_batchable` kinds."""
        assert self._chain is not None, "call ready() first"
        prepared = self._prepared(np.asarray(target, dtype=np.float64))
        return self._linearize(np.ascontiguousarray(q, dtype=np.float64), prepared)


def dtype_and_device_ok(task) -> bool:
    """Whether the pinocchio backend can serve ``task`` at all (float64 buffers on the CPU)."""
    return task.dtype == torch.float64 and task.device.type == "cpu"


def pinocchio_kernel(chain, error: NumpyEndError, backend: str, usable: bool,
                     arrays: ArrayLinearize | None) -> PinocchioLinearize | None:
    """The kernel of ``backend`` (``"auto"`` or ``"pinocchio"``) for a ``CompiledChain``, or None.

    ``"auto"``: None without pinocchio or URDF text, else a kernel limited to :data:`PINOCCHIO_MAX_BATCH`
    rows. ``"pinocchio"``: raises when pinocchio or the URDF is missing, builds (and checks) the model
    now when ``usable`` (float64 on the CPU), and takes any batch.
    """
    text = chain.urdf_text
    if backend == "auto" and (text is None or not pinocchio_available()):
        return None
    if text is None:
        raise ManifoldError("backend='pinocchio' needs a chain read from a URDF (ChainTask.from_urdf)")
    if not pinocchio_available():
        raise ManifoldError("backend='pinocchio' needs pinocchio: pip install 'torch-manifold[fast]' (PyPI 'pin')")
    auto = backend == "auto"
    kernel = PinocchioLinearize(text, chain.spec, error, chain.fk_and_jacobian,
                                PINOCCHIO_MAX_BATCH if auto else None, arrays, prefer_compiled=auto)
    if not usable:
        kernel.failure = f"the chain is {chain.dtype}, not float64 on the CPU"
    elif backend == "pinocchio":
        kernel.build()  # fail now, not at the first call
    return kernel


class NumpyLinearize:
    """``(q (B, n), target) -> (r, J)`` on float64 numpy arrays: ``kernel`` (any batch for the kinds with an array
    error, else up to its batch limit), ``torch_linearize`` (the task's torch path) beyond it; with the compiled
    kernel's loop arguments (:meth:`compiled_error`) for the loops that evaluate the task themselves."""

    def __init__(self, kernel: PinocchioLinearize,
                 torch_linearize: Callable[[Tensor, Tensor], tuple[Tensor, Tensor]]) -> None:
        self._kernel, self._torch_linearize = kernel, torch_linearize
        self._limit, self._batched = kernel.max_batch, kernel.error_batchable
        self._last: list = [None, None]  # the last target (a private copy) and its torch twin

    def _torch_target(self, target: np.ndarray) -> Tensor:
        """The same tensor for equal targets, so the torch path's per-target preparation is cached."""
        last = self._last
        if last[0] is not None and last[0].shape == target.shape and np.array_equal(last[0], target):
            return last[1]
        twin = torch.from_numpy(np.array(target, dtype=np.float64))
        last[0], last[1] = twin.numpy(), twin
        return twin

    def __call__(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self._batched or self._limit is None or q.shape[0] <= self._limit:
            return self._kernel.linearize_numpy(q, target)
        r, J = self._torch_linearize(torch.from_numpy(np.ascontiguousarray(q, dtype=np.float64)),
                                     self._torch_target(target))
        return r.numpy(), J.numpy()

    def compiled_error(self, target: np.ndarray) -> CompiledError | None:
        """See :meth:`PinocchioLinearize.compiled_error`."""
        return self._kernel.compiled_error(target)
