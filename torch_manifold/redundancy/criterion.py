"""The criterion contract of redundancy resolution and its combinations.

A criterion is any callable ``q (B, n) -> (B,)``, larger is better, differentiable in ``q`` where the optimiser
needs a gradient. :class:`Criterion` is the ``nn.Module`` base of the shipped ones; :class:`WeightedSum` and
:class:`Minimum` combine several (``0.5 * a + b`` and ``a & b`` build them too); :func:`as_criterion` turns a plain
callable into one; :func:`evaluate` calls a criterion and checks what it returned (shape ``(B,)``, finite), so a
criterion of the wrong shape or one that gives NaN is refused by name instead of spreading into the optimum.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Callable, Union, cast

import torch
from torch import nn

from ..errors import ManifoldError, ManifoldTypeError

Tensor = torch.Tensor


class Criterion(nn.Module):
    """Base class: ``forward(q (B, n)) -> (B,)``, larger is better. ``w * c`` scales, ``a + b`` sums, ``a & b``
    takes the smaller of the two (the worst case)."""

    def forward(self, q: Tensor) -> Tensor:  # pragma: no cover - subclasses define it
        raise NotImplementedError

    def value_and_gradient(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """``(value (B,), gradient (B, n))`` at ``q: (B, n)``, no graph kept: by autograd here; criteria with a
        faster closed form override it (the optimiser calls this)."""
        return autograd_value_and_gradient(self, q)

    def __add__(self, other: CriterionLike) -> WeightedSum:
        return WeightedSum([(1.0, self), (1.0, as_criterion(other))])

    def __mul__(self, weight: float) -> WeightedSum:
        return WeightedSum([(float(weight), self)])

    __rmul__ = __mul__

    def __and__(self, other: CriterionLike) -> Minimum:
        return Minimum([self, as_criterion(other)])


CriterionLike = Union[Criterion, Callable[[Tensor], Tensor]]


class CallableCriterion(Criterion):
    """A user callable ``q (B, n) -> (B,)`` as a :class:`Criterion` (its output is checked by :func:`evaluate`)."""

    def __init__(self, fn: Callable[[Tensor], Tensor], name: str | None = None) -> None:
        super().__init__()
        if not callable(fn):
            raise ManifoldTypeError(f"a criterion must be callable, got {type(fn).__name__}")
        self.fn = fn
        self.name = name or getattr(fn, "__name__", type(fn).__name__)

    def forward(self, q: Tensor) -> Tensor:
        return self.fn(q)

    def extra_repr(self) -> str:
        return self.name


def as_criterion(c: CriterionLike) -> Criterion:
    """``c`` itself when it is a :class:`Criterion`, else the callable wrapped (:class:`CallableCriterion`)."""
    return c if isinstance(c, Criterion) else CallableCriterion(c)


class WeightedSum(Criterion):
    """``sum_i w_i c_i(q)``: ``terms`` is a sequence of ``(weight, criterion)``."""

    def __init__(self, terms: Sequence[tuple[float, CriterionLike]]) -> None:
        super().__init__()
        if len(terms) == 0:
            raise ManifoldError("WeightedSum needs at least one (weight, criterion) term")
        self.weights = [float(w) for w, _ in terms]
        self.terms = nn.ModuleList([as_criterion(c) for _, c in terms])

    def _criteria(self) -> list[Criterion]:
        return [cast(Criterion, c) for c in self.terms]

    def forward(self, q: Tensor) -> Tensor:
        terms = [w * c(q) for w, c in zip(self.weights, self._criteria())]
        return torch.stack(terms, 0).sum(0)

    def value_and_gradient(self, q: Tensor) -> tuple[Tensor, Tensor]:
        parts = [c.value_and_gradient(q) for c in self._criteria()]
        value = sum(w * v for w, (v, _) in zip(self.weights, parts))
        grad = sum(w * g for w, (_, g) in zip(self.weights, parts))
        return value, grad  # type: ignore[return-value]

    def __add__(self, other: CriterionLike) -> WeightedSum:
        return WeightedSum([*zip(self.weights, self.terms), (1.0, as_criterion(other))])

    def __mul__(self, weight: float) -> WeightedSum:
        return WeightedSum([(float(weight) * w, c) for w, c in zip(self.weights, self.terms)])

    __rmul__ = __mul__


class Minimum(Criterion):
    """``min_i c_i(q)``: the worst of several criteria (each should be on a comparable scale)."""

    def __init__(self, criteria: Sequence[CriterionLike]) -> None:
        super().__init__()
        if len(criteria) == 0:
            raise ManifoldError("Minimum needs at least one criterion")
        self.criteria = nn.ModuleList([as_criterion(c) for c in criteria])

    def forward(self, q: Tensor) -> Tensor:
        return torch.stack([c(q) for c in self.criteria], 0).amin(0)

    def value_and_gradient(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """The smallest value and the gradient of the criterion that gives it (a subgradient at ties)."""
        parts = [cast(Criterion, c).value_and_gradient(q) for c in self.criteria]
        values = torch.stack([v for v, _ in parts], 0)
        low = values.argmin(0)
        grads = torch.stack([g for _, g in parts], 0)
        return values.gather(0, low[None])[0], grads.gather(0, low[None, :, None].expand(1, *grads.shape[1:]))[0]


def evaluate(criterion: Callable[[Tensor], Tensor], q: Tensor, where: str = "the samples") -> Tensor:
    """``criterion(q)`` for ``q: (B, n)``, checked: a tensor of shape ``(B,)``, finite, in ``q``'s dtype.

    Raises:
        ManifoldError: the criterion returned something else (the message names the shape or the NaN rows).
    """
    value = criterion(q)
    _check_value(value, q, where)
    return value if value.dtype == q.dtype else value.to(q.dtype)


def _check_value(value, q: Tensor, where: str) -> None:
    if not isinstance(value, torch.Tensor):
        raise ManifoldTypeError(f"the criterion must return a tensor of shape ({q.shape[0]},), "
                                f"got {type(value).__name__}")
    if value.shape != (q.shape[0],):
        raise ManifoldError(f"the criterion must map q ({q.shape[0]}, {q.shape[1]}) to shape ({q.shape[0]},), "
                            f"got {tuple(value.shape)}")
    bad = ~torch.isfinite(value.detach())
    if bool(bad.any()):
        raise ManifoldError(f"the criterion returned NaN or inf at {int(bad.sum())} of {q.shape[0]} rows of "
                            f"{where} (first at row {int(bad.nonzero()[0, 0])})")


def value_and_gradient(criterion: Callable[[Tensor], Tensor], q: Tensor,
                       where: str = "the ascent") -> tuple[Tensor, Tensor]:
    """Checked ``criterion(q) (B,)`` and its gradient ``(B, n)`` at ``q: (B, n)`` (no graph kept): a
    :class:`Criterion`'s own :meth:`Criterion.value_and_gradient`, autograd for any other callable.

    Raises:
        ManifoldError: the criterion's output is bad (:func:`evaluate`) or not differentiable in ``q``, or its
            gradient is NaN.
    """
    if isinstance(criterion, Criterion):
        value, grad = criterion.value_and_gradient(q)
        _check_value(value, q, where)
    else:
        value, grad = autograd_value_and_gradient(criterion, q, where)
    if grad.shape != q.shape:
        raise ManifoldError(f"the criterion's gradient has shape {tuple(grad.shape)}, expected {tuple(q.shape)}")
    if not bool(torch.isfinite(grad).all()):
        raise ManifoldError(f"the criterion's gradient is NaN or inf at {where} "
                            "(e.g. a square root at zero); use a smooth criterion there")
    return value.detach().to(q.dtype), grad.detach().to(q.dtype)


def autograd_value_and_gradient(criterion: Callable[[Tensor], Tensor], q: Tensor,
                                where: str = "the ascent") -> tuple[Tensor, Tensor]:
    """``criterion(q)`` (checked) and its gradient by autograd."""
    x = q.detach().clone().requires_grad_(True)
    with torch.enable_grad():
        value = evaluate(criterion, x, where)
        if not value.requires_grad:
            raise ManifoldError("the criterion is not differentiable in q (its output carries no gradient); "
                                "optimize_on_manifold ascends its gradient")
        (grad,) = torch.autograd.grad(value.sum(), x, allow_unused=True)
    return value.detach(), torch.zeros_like(x) if grad is None else grad.detach()
