"""The field contract between the implicit model and everything that queries it.

A *field* is any object with

* ``n``: the configuration dimension it is defined on;
* ``query(q: (B, n)) -> FieldQuery`` with ``phi (B,)``, ``distance (B,)``, ``gradient (B, n)`` (of ``phi``)
  and ``distance_gradient (B, n)`` (of ``distance``).

:class:`torch_manifold.ManifoldGP` is the library's field; an analytic field with the same two members works
too (the tests use one). Projection, paths, costs, planners and the optimiser adapters import this module
only, never the model: :class:`Field` is the structural type, :func:`check_field` / :func:`field_batch`
validate a field and its query batch, :func:`query_finite` answers rows the field cannot reach with
``distance = inf`` and zero gradients instead of NaN, and :func:`select_query` merges two answers row-wise.
"""
from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import torch

from .errors import ManifoldError, ManifoldTypeError, NotFittedError
from .validation import check_finite

Tensor = torch.Tensor


class FieldQuery(NamedTuple):
    """One answer of a field: ``phi (B,)``, ``distance (B,)``, ``gradient (B, n)`` of ``phi`` and
    ``distance_gradient (B, n)`` of ``distance`` (the batch dimension is dropped for a single ``(n,)`` query)."""

    phi: Tensor
    distance: Tensor
    gradient: Tensor
    distance_gradient: Tensor


@runtime_checkable
class Field(Protocol):
    """Structural type of a distance-like field over configuration space (see the module docstring)."""

    @property
    def n(self) -> int:
        """Configuration dimension."""
        ...

    def query(self, q: Tensor) -> FieldQuery:
        """``q: (B, n)`` -> :class:`FieldQuery`."""
        ...


def check_field(field: Any) -> int:
    """Validate ``field`` and return its configuration dimension.

    Raises ``TypeError`` for an object without ``query``/``n`` and ``RuntimeError`` for a field
    that reports it has not been fitted yet.
    """
    if not callable(getattr(field, "query", None)):
        raise ManifoldTypeError(f"field must provide query(q) (e.g. a fitted ManifoldGP), got {type(field).__name__}")
    fitted = getattr(field, "is_fitted", None)
    if fitted is None:
        fitted = getattr(field, "fitted", None)
    if callable(fitted):
        fitted = fitted()
    if fitted is False:
        raise NotFittedError(f"{type(field).__name__} is not fitted: call fit(...) on samples before querying it")
    try:
        n = getattr(field, "n")
    except (AttributeError, RuntimeError) as err:  # an unfitted model may not know its dimension
        raise NotFittedError(f"{type(field).__name__} is not fitted (its dimension n is unknown): {err}") from err
    if n is None:
        raise NotFittedError(f"{type(field).__name__} is not fitted (its dimension n is unknown)")
    return int(n)


def field_batch(field: Any, q: Tensor, name: str = "q") -> tuple[Tensor, bool, int]:
    """Check ``field`` and ``q`` together; return ``q`` as ``(B, n)``, whether it was a single vector, and ``n``.

    Raises ``ValueError`` when ``q``'s last dimension differs from the field's, or ``q`` holds NaN/inf.
    """
    n = check_field(field)
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(q).__name__}")
    if not q.is_floating_point():
        raise ManifoldTypeError(f"{name} must be a floating-point tensor, got dtype {q.dtype}")
    if q.dim() not in (1, 2):
        raise ManifoldError(f"{name} must have shape (B, {n}) or ({n},), got {tuple(q.shape)}")
    if q.shape[-1] != n:
        raise ManifoldError(
            f"{name} has {q.shape[-1]} columns but the field is defined on configurations of dimension {n}"
        )
    check_finite(q, name)
    single = q.dim() == 1
    return (q.unsqueeze(0) if single else q), single, n


def query_finite(field: Any, q: Tensor) -> FieldQuery:
    """``field.query(q)`` whose distance and gradients are NaN-free: rows the field cannot answer
    (``phi <= 0`` far from every sample) get ``distance = inf`` and zero gradients, so callers treat
    them as out of reach instead of propagating NaN."""
    res = field.query(q)
    d = res.distance
    g = res.gradient
    gd = res.distance_gradient
    # fast path: one reduction tells whether anything needs cleaning (NaN/inf anywhere -> non-finite sum)
    if bool(torch.isfinite(d.sum() + g.sum() + gd.sum())):
        return FieldQuery(res.phi, d, g, gd)
    bad = ~torch.isfinite(d)
    ok_rows = (~bad).unsqueeze(-1)
    g = torch.where(ok_rows & torch.isfinite(g), g, torch.zeros_like(g))
    gd = torch.where(ok_rows & torch.isfinite(gd), gd, torch.zeros_like(gd))
    d = torch.where(bad, torch.full_like(d, float("inf")), d)
    return FieldQuery(res.phi, d, g, gd)




def select_query(mask: Tensor, new: FieldQuery, old: FieldQuery) -> FieldQuery:
    """Row-wise ``where(mask, new, old)`` over the four fields of two queries (differentiable)."""
    m1 = mask
    m2 = mask.unsqueeze(-1)
    return FieldQuery(
        torch.where(m1, new.phi, old.phi),
        torch.where(m1, new.distance, old.distance),
        torch.where(m2, new.gradient, old.gradient),
        torch.where(m2, new.distance_gradient, old.distance_gradient),
    )
