"""One small array vocabulary for torch tensors and numpy arrays: the hot loops' fast-path switch.

The solver loop, the tracer, the frontier and the samplers' bookkeeping (initial search, components, assembly,
random IK) are written once, against the namespace returned by
:func:`namespace` (plus the operators and methods torch and numpy share: ``+ - * / @``, comparisons,
``& | ~``, indexing, ``reshape``, ``.sum(axis)``, ``.any()``, ``.all()``). On small batches the per-step
cost is interpreter and dispatch overhead, not arithmetic, and a numpy call costs 2-5 times less than the
same torch call, so a task that offers a numpy kernel (:meth:`TaskMap.numpy_kernel`) runs those loops on
numpy arrays (:func:`kernel_for`); everything else, autograd, CUDA and float32 runs them on torch. Both
give the same numbers (the tests compare them to 1e-9). The two namespaces are :class:`~.torch_ops.TorchOps` and
:class:`~.numpy_ops.NumpyOps` (importable from here too).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch

from .numpy_ops import NumpyOps, solve_vector
from .torch_ops import TorchOps

Array = Any  # a torch.Tensor or a numpy.ndarray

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


__all__ = ["Array", "BACKENDS", "Kernel", "NumpyOps", "Ops", "TorchOps", "kernel_for", "namespace", "plain_float64",
           "solve_vector"]
