"""Preferring high criterion values in a planner's graph search, and a criterion's minimum along a path.

A criterion is a :class:`torch_manifold.redundancy.Criterion` or any callable ``q (B, n) -> (B,)``, larger is
better (turned into one by :func:`check_criterion`). A planner that should keep it high along its path

1. evaluates it at its graph's nodes (:func:`criterion_values`, checked: shape ``(B,)``, finite);
2. takes the range of those values (:func:`value_range`), so that the preference is scale-free: a value is read
   as ``u = (v - low) / (high - low)`` in ``[0, 1]`` (``1``: the best node of the graph);
3. weights its edges by :func:`edge_costs`: ``length * exp(weight * (1 - min(u_a, u_b)))``, the joint-space length
   stretched by the worse end's shortfall (``weight = 0``: the plain length; the larger ``weight``, the more a
   shortest route behaves like the route whose lowest value is highest, at most ``exp(weight)`` times longer per
   unit of length), or, where the search charges nodes instead of edges, adds :func:`sample_costs`;
4. reports the criterion's minimum along the path it returns (:func:`path_minimum`).

Every cost is non-negative and finite, so Dijkstra and dynamic programming over layers stay exact.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..redundancy import Criterion, as_criterion, evaluate

Tensor = torch.Tensor

DEFAULT_WEIGHT = 8.0


class PathMinimum(NamedTuple):
    """The criterion's smallest value along a path (``value``) and the waypoint where it is reached (``at``)."""

    value: float
    at: int


def check_criterion(criterion: Criterion | Callable[[Tensor], Tensor], name: str = "criterion") -> Criterion:
    """``criterion`` as a :class:`~torch_manifold.redundancy.Criterion` (a callable ``q (B, n) -> (B,)`` wrapped).

    Raises:
        ManifoldTypeError: ``criterion`` is not callable (the message names ``name``).
    """
    if not callable(criterion):
        raise ManifoldTypeError(f"{name} must be a Criterion or a callable q (B, n) -> (B,), "
                                f"got {type(criterion).__name__}")
    return as_criterion(criterion)


def check_weight(weight: float, name: str = "criterion_weight") -> float:
    """``weight`` as a finite float ``>= 0``.

    Raises:
        ManifoldError: ``weight`` is not a number, negative, NaN or inf (the message names ``name``).
    """
    try:
        w = float(weight)
    except (TypeError, ValueError):
        raise ManifoldTypeError(f"{name} must be a number >= 0, got {type(weight).__name__}") from None
    if not math.isfinite(w) or w < 0:
        raise ManifoldError(f"{name} must be finite and >= 0, got {weight!r}")
    return w


def criterion_values(criterion: Callable[[Tensor], Tensor], q: Tensor, where: str = "the planner's samples",
                     chunk: int = 4096, name: str = "criterion") -> Tensor:
    """The criterion at ``q: (N, n)``, ``(N,)`` in ``q``'s dtype, evaluated in chunks of ``chunk`` rows without
    a graph.

    Raises:
        ManifoldError: the criterion returned a wrong shape, NaN or inf (the message starts with ``name`` and
            names ``where`` and the first bad row), or ``q`` is not ``(N, n)``.
    """
    if q.ndim != 2:
        raise ManifoldError(f"criterion_values needs q of shape (N, n), got {tuple(q.shape)}")
    if q.shape[0] == 0:
        return q.new_zeros(0)
    parts = []
    with torch.no_grad():
        for start in range(0, q.shape[0], chunk):
            rows = q[start:start + chunk]
            label = where if start == 0 else f"{where} (rows from {start})"
            try:
                parts.append(evaluate(criterion, rows, label).detach())
            except ManifoldTypeError as err:
                raise ManifoldTypeError(f"{name}: {err}") from None
            except ManifoldError as err:
                raise ManifoldError(f"{name}: {err}") from None
    return torch.cat(parts)


def value_range(*values: Tensor) -> tuple[float, float]:
    """``(low, high)``: the smallest and largest of every tensor of ``values`` (each ``(N_i,)``, finite);
    ``(0.0, 0.0)`` when all are empty."""
    flat = [v.reshape(-1) for v in values if v.numel()]
    if not flat:
        return 0.0, 0.0
    every = torch.cat(flat)
    return float(every.min()), float(every.max())


def shortfall(values: Tensor, low: float, high: float) -> Tensor:
    """``1 - u`` with ``u = (values - low) / (high - low)`` clamped to ``[0, 1]`` (same shape as ``values``; all
    zero when ``high <= low``: a constant criterion prefers nothing)."""
    if not high > low:
        return torch.zeros_like(values)
    return ((high - values) / (high - low)).clamp(0.0, 1.0)


def edge_costs(lengths: Tensor, values_a: Tensor, values_b: Tensor, low: float, high: float,
               weight: float = DEFAULT_WEIGHT) -> Tensor:
    """Edge weights preferring high criterion values: ``lengths * exp(weight * shortfall(min(values_a, values_b)))``.

    Args:
        lengths: ``(...)`` the edges' joint-space lengths (``>= 0``).
        values_a, values_b: the criterion at the edges' two ends, broadcastable to ``lengths`` (e.g. ``(M, 1)`` and
            ``(1, K)`` against a ``(M, K)`` distance matrix between two layers).
        low, high: the value range the preference is scaled by (:func:`value_range` over the graph's nodes).
        weight: ``>= 0``; ``0`` gives ``lengths`` back.

    Returns:
        ``(...)`` the costs, the broadcast shape, ``>= lengths`` (``inf`` lengths stay ``inf``).
    """
    w = check_weight(weight)
    worse = torch.minimum(values_a, values_b)
    return lengths * torch.exp(w * shortfall(worse, low, high))


def sample_costs(values: Tensor, low: float, high: float, weight: float = DEFAULT_WEIGHT,
                 length_scale: float = 1.0) -> Tensor:
    """Node costs for searches that charge samples rather than edges: ``length_scale * (exp(weight * shortfall) -
    1)``, ``(N,)`` for ``values: (N,)``; ``0`` at the best node, ``length_scale * (exp(weight) - 1)`` at the worst.

    ``length_scale`` (rad) puts the cost in the units of the search's lengths, e.g. the typical edge length.
    """
    w = check_weight(weight)
    if not (math.isfinite(length_scale) and length_scale >= 0):
        raise ManifoldError(f"length_scale must be finite and >= 0, got {length_scale!r}")
    return length_scale * torch.expm1(w * shortfall(values, low, high))


def path_minimum(criterion: Callable[[Tensor], Tensor], path: Tensor, where: str = "the path",
                 name: str = "criterion") -> PathMinimum:
    """The criterion's smallest value over the waypoints of ``path: (T, n)`` and the waypoint reaching it.

    Raises:
        ManifoldError: an empty path, or a bad criterion output (:func:`criterion_values`).
    """
    if path.ndim != 2 or path.shape[0] == 0:
        raise ManifoldError(f"path_minimum needs a path of shape (T, n) with T >= 1, got {tuple(path.shape)}")
    values = criterion_values(criterion, path, where, name=name)
    index = int(values.argmin())
    return PathMinimum(float(values[index]), index)


def record_minimum(plan, criterion: Callable[[Tensor], Tensor], weight: float) -> None:
    """Write ``criterion_min`` (the criterion's minimum over ``plan.wrapped_path: (T, n)``) and ``criterion_weight``
    into a successful plan's ``info``; a failed plan is left as it is."""
    if plan.success:
        plan.info.update(criterion_min=path_minimum(criterion, plan.wrapped_path, "the returned path").value,
                         criterion_weight=weight)
