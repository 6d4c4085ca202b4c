"""Task maps from any differentiable callable: the map need not be forward kinematics."""
from __future__ import annotations

from typing import Callable

import torch
from torch.func import jacfwd, jacrev, vmap

from ..errors import ManifoldError, ManifoldTypeError
from .base import TaskMap

Tensor = torch.Tensor


class FunctionTask(TaskMap):
    """Wrap ``fn: (n,) -> (m,)`` (or a batched ``(B, n) -> (B, m)``) as a task map.

    The Jacobian comes from ``torch.func`` (``vmap`` over ``jacfwd`` when ``m >= n``, ``jacrev``
    otherwise) unless ``jacobian_fn: (B, n) -> (B, m, n)`` is given.

    Args:
        fn: the task-defining map. Must be written with out-of-place torch ops on one
            configuration when no ``jacobian_fn`` is supplied (``batched=False``).
        n, m: configuration and task dimensions.
        jacobian_fn: optional analytic Jacobian, batched.
        batched: ``fn`` already maps ``(B, n) -> (B, m)``. Needed if it cannot run under ``vmap``;
            the automatic Jacobian then uses the batch-sum trick of ``jacrev`` on the batch.
        lower, upper, periodic: as in :class:`TaskMap`.
    """

    def __init__(
        self,
        fn: Callable[[Tensor], Tensor],
        n: int,
        m: int,
        jacobian_fn: Callable[[Tensor], Tensor] | None = None,
        batched: bool = False,
        lower: Tensor | None = None,
        upper: Tensor | None = None,
        periodic: Tensor | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if not callable(fn):
            raise ManifoldTypeError("fn must be callable")
        super().__init__(n, m, lower=lower, upper=upper, periodic=periodic, dtype=dtype)
        self.fn = fn
        self.jacobian_fn = jacobian_fn
        self.batched = bool(batched)
        if jacobian_fn is None:
            if self.batched:
                # rows of a batched map are independent: d(sum_b f(q_b))/dq_b = J_b
                self._jac = lambda q: jacrev(lambda x: self.fn(x).sum(0))(q).permute(1, 0, 2)
            else:
                inner = jacfwd(fn) if m >= n else jacrev(fn)
                self._jac = vmap(inner)
        else:
            self._jac = jacobian_fn

    def _value(self, q: Tensor) -> Tensor:
        p = self.fn(q) if self.batched else vmap(self.fn)(q)
        if p.dim() == 1 and self.m == 1:
            p = p.unsqueeze(-1)
        if p.shape != (q.shape[0], self.m):
            raise ManifoldError(f"fn returned shape {tuple(p.shape)}, expected ({q.shape[0]}, {self.m})")
        return p

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        J = self._jac(q).reshape(q.shape[0], self.m, self.n)
        return self._value(q) - target, J

    def extra_repr(self) -> str:
        return f"fn={getattr(self.fn, '__name__', repr(self.fn))}, n={self.n}, m={self.m}"
