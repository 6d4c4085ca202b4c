"""One small array vocabulary for torch tensors and numpy arrays: the hot loops' fast-path switch.

The solver loop, the tracer, the frontier and the samplers' bookkeeping (initial search, components, assembly,
random IK) are written once, against the namespace returned by
:func:`namespace` (plus the operators and methods torch and numpy share: ``+ - * / @``, comparisons,
``& | ~``, indexing, ``reshape``, ``.sum(axis)``, ``.any()``, ``.all()``). On small batches the per-step
cost is interpreter and dispatch overhead, not arithmetic, and a numpy call costs 2-5 times less than the
same torch call, so a task that offers a numpy kernel (:meth:`TaskMap.numpy_kernel`) runs those loops on
numpy arrays (:func:`kernel_for`); everything else, autograd, CUDA and float32 runs them on torch. Both
give the same numbers (the tests compare them to 1e-9).
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

try:  # numpy's batched LAPACK solve without the Python-level checks of np.linalg.solve (3x less overhead)
    from numpy.linalg import _umath_linalg

    _gufunc_solve: Any = _umath_linalg.solve
    _gufunc_solve1: Any = _umath_linalg.solve1
    _gufunc_svd: Any = _umath_linalg.svd_f  # the full SVD behind np.linalg.svd (NaN rows give NaN, not an error)
except (ImportError, AttributeError):  # pragma: no cover - a numpy without it falls back to np.linalg
    _gufunc_solve = _gufunc_solve1 = _gufunc_svd = None

# the ufunc behind np.clip, without its Python wrapper (np.clip costs 2.5x more on a small row); None: np.clip
_clip_ufunc: Any = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", None)

Array = Any  # a torch.Tensor or a numpy.ndarray


def solve_vector(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A x = b`` for one ``A: (m, m)`` and ``b: (m,)`` (LAPACK, without ``np.linalg.solve``'s checks; run inside
    ``np.errstate`` so that a singular ``A`` gives NaN silently)."""
    if _gufunc_solve1 is not None:
        return _gufunc_solve1(A, b)
    try:  # pragma: no cover - a numpy without the gufunc
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:  # pragma: no cover
        return np.full(b.shape, np.nan)

_is_wrapped = getattr(getattr(torch._C, "_functorch", None), "is_functorch_wrapped_tensor", None)


def plain_float64(t: torch.Tensor) -> bool:
    """A CPU float64 tensor without autograd history or ``torch.func`` wrapper: one whose numpy view loses
    nothing torch offers (the caller also checks that no forward-mode AD level is open where that matters)."""
    if t.dtype is not torch.float64 or t.requires_grad or not t.is_cpu:
        return False
    if _is_wrapped is not None:
        return not _is_wrapped(t)
    try:  # without the functorch query: wrapped tensors have no storage
        t.numpy()
    except RuntimeError:
        return False
    return True


class TorchOps:
    """The vocabulary on torch tensors."""

    name = "torch"
    where = staticmethod(torch.where)
    cos = staticmethod(torch.cos)
    sin = staticmethod(torch.sin)
    sqrt = staticmethod(torch.sqrt)
    isfinite = staticmethod(torch.isfinite)
    sign = staticmethod(torch.sign)

    @staticmethod
    def concat(xs, axis: int = 0):
        return torch.cat(tuple(xs), axis)

    @staticmethod
    def stack(xs, axis: int = 0):
        return torch.stack(tuple(xs), axis)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return torch.zeros(shape, dtype=like.dtype if dtype is None else dtype, device=like.device)

    @staticmethod
    def flags(shape, like, value: bool = False):
        return torch.full(shape, value, dtype=torch.bool, device=like.device)

    @staticmethod
    def indices(shape, like):
        """Zeros of the index dtype (counts, labels) on ``like``'s device."""
        return torch.zeros(shape, dtype=torch.long, device=like.device)

    @staticmethod
    def arange(n: int, like):
        return torch.arange(n, device=like.device)

    @staticmethod
    def eye(m: int, like):
        return torch.eye(m, dtype=like.dtype, device=like.device)

    @staticmethod
    def norm(x):
        return torch.linalg.vector_norm(x, dim=-1)

    @staticmethod
    def mT(x):
        return x.mT

    @staticmethod
    def swapaxes(x, a: int, b: int):
        return x.transpose(a, b)

    @staticmethod
    def solve(A, b):
        """Batched ``A x = b``: ``x`` and ``ok (B,)`` (False where ``A`` is singular)."""
        x, info = torch.linalg.solve_ex(A, b)
        return x, info == 0

    @staticmethod
    def solve_values(A, b):
        """Batched ``A x = b``, the solution only (rows of a singular ``A`` are NaN or inf)."""
        return torch.linalg.solve_ex(A, b)[0]

    @staticmethod
    def add_diagonal(A, lam):
        """``A[b] += lam[b] I`` in place (``A: (B, m, m)``, ``lam: (B,)``); returns ``A``."""
        A.diagonal(dim1=-2, dim2=-1).add_(lam[:, None])
        return A

    @staticmethod
    def quiet():
        """Context of a hot loop (nothing to set for torch)."""
        return contextlib.nullcontext()

    @staticmethod
    def null_basis(J, k: int):
        return torch.linalg.svd(J, full_matrices=True)[2][:, -k:, :].mT

    @staticmethod
    def svd(J):
        """Singular values ``(B, m)`` (descending) and right singular vectors ``Vh (B, n, n)``."""
        _, S, Vh = torch.linalg.svd(J, full_matrices=True)
        return S, Vh

    @staticmethod
    def remainder(x, m: float):
        return torch.remainder(x, m)

    @staticmethod
    def clip(x, lo, hi):
        return torch.clamp(x, lo, hi)

    @staticmethod
    def nonzero(mask):
        return mask.nonzero().reshape(-1)

    @staticmethod
    def copy(x):
        return x.clone()

    @staticmethod
    def nan_to_num(x):
        return torch.nan_to_num(x)

    @staticmethod
    def repeat(x, r: int, axis: int = 0):
        return x.repeat_interleave(r, axis)

    @staticmethod
    def flip(x, axis: int):
        return x.flip(axis)

    @staticmethod
    def astype_like(x, like):
        return x.to(like.dtype)

    @staticmethod
    def argmax(x, axis: int):
        return x.argmax(axis)

    @staticmethod
    def amin(x, axis: int):
        return torch.amin(x, axis)

    @staticmethod
    def take(x, idx, axis: int):
        return x.gather(axis, idx)

    @staticmethod
    def cumsum(x, axis: int):
        return x.cumsum(axis)

    @staticmethod
    def bincount(x, minlength: int = 0):
        return torch.bincount(x, minlength=minlength)

    @staticmethod
    def to_torch(x, like: torch.Tensor) -> torch.Tensor:
        return x

    @staticmethod
    def from_torch(t: torch.Tensor):
        return t


class NumpyOps:
    """The vocabulary on numpy arrays (the small-batch fast path)."""

    name = "numpy"
    where = staticmethod(np.where)
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    sqrt = staticmethod(np.sqrt)
    isfinite = staticmethod(np.isfinite)
    sign = staticmethod(np.sign)

    @staticmethod
    def concat(xs, axis: int = 0):
        return np.concatenate(tuple(xs), axis)

    @staticmethod
    def stack(xs, axis: int = 0):
        return np.stack(tuple(xs), axis)

    @staticmethod
    def zeros(shape, like, dtype=None):
        return np.zeros(shape, dtype=like.dtype if dtype is None else dtype)

    @staticmethod
    def flags(shape, like, value: bool = False):
        return np.full(shape, value, dtype=bool)

    @staticmethod
    def indices(shape, like):
        """Zeros of the index dtype (counts, labels)."""
        return np.zeros(shape, dtype=np.int64)

    @staticmethod
    def arange(n: int, like):
        return np.arange(n)

    @staticmethod
    def eye(m: int, like):
        return np.eye(m, dtype=like.dtype)

    @staticmethod
    def norm(x):
        return np.sqrt((x * x).sum(-1))

    @staticmethod
    def mT(x):
        return np.swapaxes(x, -1, -2)

    @staticmethod
    def swapaxes(x, a: int, b: int):
        return np.swapaxes(x, a, b)

    @staticmethod
    def solve(A, b):
        """Batched ``A x = b``: ``x`` and ``ok (B,)``; singular rows get NaN and ``ok = False``.

        Run inside :meth:`quiet` so that a singular row gives NaN silently instead of a floating-point warning.
        """
        if _gufunc_solve is not None:
            x = _gufunc_solve(A, b)
            return x, np.isfinite(x).all((-2, -1))
        try:
            return np.linalg.solve(A, b), np.ones(A.shape[0], dtype=bool)
        except np.linalg.LinAlgError:
            x = np.full(b.shape, np.nan, dtype=b.dtype)
            ok = np.zeros(A.shape[0], dtype=bool)
            for i in range(A.shape[0]):
                try:
                    x[i] = np.linalg.solve(A[i], b[i])
                    ok[i] = True
                except np.linalg.LinAlgError:
                    pass
            return x, ok

    @staticmethod
    def solve_values(A, b):
        """Batched ``A x = b``, the solution only (run inside :meth:`quiet`; singular rows become NaN)."""
        if _gufunc_solve is not None:
            return _gufunc_solve(A, b)
        return NumpyOps.solve(A, b)[0]

    @staticmethod
    def add_diagonal(A, lam):
        """``A[b] += lam[b] I`` in place (``A: (B, m, m)``, ``lam: (B,)``); returns ``A``."""
        np.einsum("...ii->...i", A)[...] += lam[:, None]
        return A

    @staticmethod
    def quiet():
        """Context of a hot loop: floating-point warnings off (singular rows become NaN and are tested for)."""
        return np.errstate(all="ignore")

    @staticmethod
    def null_basis(J, k: int):
        return np.swapaxes(NumpyOps.svd(J)[1][:, -k:, :], -1, -2)

    @staticmethod
    def svd(J):
        """Singular values ``(B, m)`` (descending) and right singular vectors ``Vh (B, n, n)`` (run inside
        :meth:`quiet` where a row may hold NaN)."""
        _, S, Vh = np.linalg.svd(J, full_matrices=True) if _gufunc_svd is None else _gufunc_svd(J)
        return S, Vh

    @staticmethod
    def remainder(x, m: float):
        return np.mod(x, m)

    @staticmethod
    def clip(x, lo, hi):
        if _clip_ufunc is None or lo is None or hi is None:
            return np.clip(x, lo, hi)
        return _clip_ufunc(x, lo, hi)

    @staticmethod
    def nonzero(mask):
        return np.nonzero(mask)[0]

    @staticmethod
    def copy(x):
        return x.copy()

    @staticmethod
    def nan_to_num(x):
        return np.nan_to_num(x)

    @staticmethod
    def repeat(x, r: int, axis: int = 0):
        return np.repeat(x, r, axis)

    @staticmethod
    def flip(x, axis: int):
        return np.flip(x, axis)

    @staticmethod
    def astype_like(x, like):
        return x.astype(like.dtype)

    @staticmethod
    def argmax(x, axis: int):
        return np.argmax(x, axis)

    @staticmethod
    def amin(x, axis: int):
        return np.amin(x, axis)

    @staticmethod
    def take(x, idx, axis: int):
        return np.take_along_axis(x, idx, axis)

    @staticmethod
    def cumsum(x, axis: int):
        return np.cumsum(x, axis)

    @staticmethod
    def bincount(x, minlength: int = 0):
        return np.bincount(x, minlength=minlength)

    @staticmethod
    def to_torch(x, like: torch.Tensor) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(x))
        return t if like.is_cpu else t.to(like.device)

    @staticmethod
    def from_torch(t: torch.Tensor):
        return t.detach().cpu().numpy()


Ops = Any  # TorchOps or NumpyOps


def namespace(x: Array) -> Ops:
    """The vocabulary of ``x``'s array type."""
    return NumpyOps if isinstance(x, np.ndarray) else TorchOps


@dataclass(frozen=True)
class Kernel:
    """A task's residual-and-Jacobian map in one array type: ``linearize(q (B, n), target) -> (r, J)``; ``compiled``
    (numpy kernels of the compiled array kernel only): ``target -> CompiledError | None``, the arguments with which
    a compiled loop evaluates the same rows itself (:class:`~torch_manifold.tasks.fused_kernel.CompiledError`)."""

    linearize: Callable[[Array, Array], tuple[Array, Array]]
    xp: Ops
    compiled: Callable[[Array], Any] | None = None

    def array(self, t: torch.Tensor) -> Array:
        """A torch tensor in this kernel's array type."""
        return self.xp.from_torch(t)

    def tensor(self, x: Array, like: torch.Tensor) -> torch.Tensor:
        """An array of this kernel back as a torch tensor on ``like``'s device."""
        return self.xp.to_torch(x, like)


BACKENDS = ("auto", "torch", "numpy")


def kernel_for(task, backend: str = "auto") -> Kernel:
    """The kernel the loops run on: numpy when ``task.numpy_kernel()`` offers one for a CPU float64 task
    (``backend="auto"`` or ``"numpy"``), else the task's torch hot path ``linearize``."""
    from .errors import ManifoldError

    if backend not in BACKENDS:
        raise ManifoldError(f"backend must be one of {BACKENDS}, got {backend!r}")
    fast = None
    if backend != "torch" and task.device.type == "cpu" and task.dtype == torch.float64:
        maker = getattr(task, "numpy_kernel", None)
        fast = maker() if callable(maker) else None
    if backend == "numpy" and fast is None:
        raise ManifoldError(f"backend='numpy' needs a CPU float64 task with a numpy kernel; "
                            f"{type(task).__name__} offers none here")
    if fast is not None:
        return Kernel(fast, NumpyOps, getattr(fast, "compiled_error", None))
    return Kernel(task.linearize, TorchOps)
