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

Optional members a field may have (read with ``getattr``, never required): ``lengthscale`` (the SE kernel's
``l``, used by the mean-shift step), ``max_distance`` (the cap of ``distance``: a row at the cap is beyond
the field's reach), ``dtype`` and ``device`` (else read from an ``nn.Module``'s buffers), ``samples``
(configurations ``(N, n)`` known to lie on the manifold, e.g. those it was fitted on: read by
:func:`field_samples`), ``iterate_projection(q, method, max_steps, tol, max_step_length)`` (the safeguarded
iteration of :func:`torch_manifold.projection.project` run by the field itself, a compiled twin of that loop: a
:class:`FieldIteration`, or ``None`` where it does not serve the call).

Input rules shared by every layer above (:func:`field_batch`): integer and bool ``q`` are converted to the
field's dtype (:func:`field_dtype`); a ``q`` on another device than the field is refused with both devices
named; an empty batch ``(0, n)`` is valid and every query of it is empty (:func:`query_finite` does not call
the field). float16/bfloat16 ``q`` keep their dtype here; layers compute with them in
:func:`working_dtype` (at least float32) and return the caller's dtype. Helpers for those rules:
:func:`field_dtype`, :func:`field_device`, :func:`check_device` (a mismatch error that names both sides),
:func:`working_dtype` and :func:`empty_query`.
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple, Protocol, runtime_checkable

import torch
from torch import nn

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


class FieldIteration(NamedTuple):
    """A field's own run of the projection iteration (its optional ``iterate_projection`` member): ``q (B, n)`` the
    rows reached, ``query`` the field there, ``measure (B,)`` (distance, or mean-shift step length), ``accepted (B,)``
    long steps taken, and ``(B,)`` bool masks: ``stalled`` (a step without progress stopped the row) and the verdict
    of :func:`torch_manifold.projection.status.field_outcome` (``near``, ``on``, ``moving``, ``field_converged``)."""

    q: Tensor
    query: FieldQuery
    measure: Tensor
    accepted: Tensor
    stalled: Tensor
    near: Tensor
    on: Tensor
    moving: Tensor
    field_converged: Tensor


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
        n = field.n
    except (AttributeError, RuntimeError) as err:  # an unfitted model may not know its dimension
        raise NotFittedError(f"{type(field).__name__} is not fitted (its dimension n is unknown): {err}") from err
    if n is None:
        raise NotFittedError(f"{type(field).__name__} is not fitted (its dimension n is unknown)")
    return int(n)


def field_dtype(field: Any) -> torch.dtype:
    """The floating dtype a field computes in: ``field.dtype``, else the first floating buffer or parameter of
    an ``nn.Module`` field, else float64 (the library's default)."""
    dtype = getattr(field, "dtype", None)
    if isinstance(dtype, torch.dtype) and dtype.is_floating_point:
        return dtype
    if isinstance(field, nn.Module):
        for t in _module_tensors(field):
            if t.is_floating_point():
                return t.dtype
    return torch.float64


def field_device(field: Any) -> torch.device | None:
    """The device a field lives on: ``field.device``, else that of an ``nn.Module`` field's first buffer or
    parameter, else ``None`` (unknown: no device check)."""
    if isinstance(field, nn.Module) and not hasattr(type(field), "device"):  # no __getattr__ miss on the hot path
        for t in _module_tensors(field):
            return t.device
        return None
    device = getattr(field, "device", None)
    if isinstance(device, (torch.device, str)):
        return torch.device(device)
    if isinstance(field, nn.Module):
        for t in _module_tensors(field):
            return t.device
    return None


def field_samples(field: Any, n: int) -> Tensor | None:
    """The optional ``samples`` member of a field: configurations ``(N, n)`` on its manifold (a method or an
    attribute), ``None`` when the field has none; anything other than a finite floating ``(N, n)`` tensor is
    refused by name."""
    samples = getattr(field, "samples", None)
    if callable(samples):
        samples = samples()
    if samples is None:
        return None
    if not isinstance(samples, torch.Tensor) or not samples.is_floating_point() or samples.dim() != 2 \
            or samples.shape[1] != n:
        raise ManifoldTypeError(f"{type(field).__name__}.samples must be a floating (N, {n}) tensor of "
                                f"configurations, got {type(samples).__name__} {tuple(getattr(samples, 'shape', ()))}")
    if samples.numel() and not bool(torch.isfinite(samples).all()):
        raise ManifoldError(f"{type(field).__name__}.samples contains NaN or inf")
    return samples.detach()


def _module_tensors(module: nn.Module) -> Iterator[Tensor]:
    yield from module.buffers()
    yield from module.parameters()


def working_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype a layer computes in for inputs of ``dtype``: float16/bfloat16 -> float32, else ``dtype``."""
    return torch.float32 if dtype in (torch.float16, torch.bfloat16) else dtype


def check_device(q: Tensor, device: torch.device | None, name: str = "q", other: str = "the field") -> None:
    """Raise :class:`ManifoldError` naming both sides when ``q`` is not on ``device`` (``None``: no check)."""
    if device is None or q.device == device:
        return
    if device.type == q.device.type and device.index is None:  # "cuda" matches "cuda:0"
        return
    raise ManifoldError(f"{name} is on {q.device} but {other} is on {device}; move one with .to()")


def field_batch(field: Any, q: Tensor, name: str = "q") -> tuple[Tensor, bool, int]:
    """Check ``field`` and ``q`` together; return ``q`` as ``(B, n)``, whether it was a single vector, and ``n``.

    Integer and bool ``q`` come back in the field's dtype (:func:`field_dtype`); floating ``q`` keep theirs.
    ``B = 0`` is allowed. Raises :class:`ManifoldError` when ``q``'s last dimension differs from the field's,
    ``q`` holds NaN/inf, is complex, or sits on another device than the field (both devices named).
    """
    n = check_field(field)
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(q).__name__}")
    if q.is_complex():
        raise ManifoldTypeError(f"{name} must be a real tensor, got dtype {q.dtype}")
    if q.dim() not in (1, 2):
        raise ManifoldError(f"{name} must have shape (B, {n}) or ({n},), got {tuple(q.shape)}")
    if q.shape[-1] != n:
        raise ManifoldError(
            f"{name} has {q.shape[-1]} columns but the field is defined on configurations of dimension {n}"
        )
    check_device(q, field_device(field), name)
    if not q.is_floating_point():
        q = q.to(field_dtype(field))
    check_finite(q, name)
    single = q.dim() == 1
    return (q.unsqueeze(0) if single else q), single, n


def empty_query(q: Tensor) -> FieldQuery:
    """The answer to an empty batch ``q: (0, n)``: four empty tensors in ``q``'s dtype and device."""
    e = q.new_zeros(q.shape[:-1])
    return FieldQuery(e, e.clone(), q.new_zeros(q.shape), q.new_zeros(q.shape))


def query_finite(field: Any, q: Tensor) -> FieldQuery:
    """``field.query(q)`` whose distance and gradients are NaN-free: rows the field cannot answer
    (``phi <= 0`` far from every sample) get ``distance = inf`` and zero gradients, so callers treat
    them as out of reach instead of propagating NaN. An empty batch is answered without calling the field."""
    if q.numel() == 0:
        return empty_query(q)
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
