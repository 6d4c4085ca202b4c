"""Projected gradient ascent on the manifold: the criterion's tangent gradient, a step, the shared solver back.

One iteration, for every row still moving: the step ``q + L u / |u|`` along the tangent gradient ``u``
(:func:`~.tangent.tangent_gradient`), back onto ``f(q) = p*`` by the library's solver (:mod:`.retract`: inside the
joint space, wrapped and clipped into the enforced limits; a step that meets a limit lands on it), and kept only when it
is on the manifold, free (with a collision test) and better. A kept step sets the next length ``L`` from the
secant of the slopes at the step's two ends (where the slope along the step vanishes: a Newton step, at most twice
the last; behind the row when the slope changed sign); a refused one shortens ``L`` to the secant's peak (at most
half of it). A row stops when ``L`` falls below ``step_tol``, the gain the next step promises is below
``value_tol`` (relative), or its tangent gradient vanishes, so the returned rows are always ones that were
accepted: exact, in limits, free.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..space import JointSpace
from ..tasks.base import TaskMap
from .criterion import value_and_gradient
from .retract import retract
from .tangent import tangent_gradient

Tensor = torch.Tensor
FreeTest = Callable[[Tensor], "tuple[Tensor, Tensor | None]"]
FLAT = 1e-9
"""A row whose tangent gradient is below this fraction of the criterion's full gradient stops (at a stationary
point of the manifold, or where the joints held at their limits leave no direction)."""


@dataclass(frozen=True)
class AscentSettings:
    """Knobs of :func:`ascend`.

    Args:
        initial_step: first step length (rad), e.g. half the sample spacing.
        max_step: longest step (rad).
        step_tol: a row stops when its step length falls below this (rad).
        value_tol: ... or when the gain its next step promises (half the slope times the length, the secant model
            of the criterion along the step) is below this, relative to the value.
        boundary_tol: the same for a row whose trials leave the free space (a collision-bound optimum, approached
            by halving): it stops once the most a shorter step could gain is below this, relative to the value.
        max_iterations: iterations at most.
        tol: residual norm the solver reaches on every accepted row.
        solver_iterations: iteration cap of each solver call.
    """

    initial_step: float = 0.05
    max_step: float = 0.25
    step_tol: float = 1e-7
    value_tol: float = 1e-9
    boundary_tol: float = 1e-6
    max_iterations: int = 60
    tol: float = 1e-10
    solver_iterations: int = 30


@dataclass
class AscentResult:
    """Rows after the ascent: ``q (B, n)``, ``value (B,)``, ``residual (B,)`` (norm), ``iterations`` run, and
    ``accepted (B,)`` long, the steps each row kept."""

    q: Tensor
    value: Tensor
    residual: Tensor
    iterations: int
    accepted: Tensor


class _Rows:
    """The state of the ascent: rows, values, tangent gradients, step lengths, activity."""

    def __init__(self, q: Tensor, value: Tensor, u: Tensor, residual: Tensor, length: float) -> None:
        self.q, self.value, self.u, self.residual = q, value, u, residual
        self.flat = torch.zeros(value.shape, dtype=torch.bool, device=value.device)
        self.clear: Tensor | None = None  # the collision test's clearance of every row, where it reports one
        self.owner: Tensor | None = None  # the target of every row
        self.length = torch.full_like(value, length)
        self.accepted = torch.zeros(value.shape, dtype=torch.long, device=value.device)


def _tangent(task: TaskMap, criterion, q: Tensor, tgt: Tensor, space: JointSpace) -> tuple[Tensor, Tensor, Tensor]:
    """Value, tangent gradient and whether that is flat (below ``FLAT`` of the full gradient: a stationary point
    of the manifold, or one held at a limit)."""
    value, g = value_and_gradient(criterion, q)
    with torch.no_grad():
        J = task.linearize(q, tgt)[1]
    u = tangent_gradient(J.to(q.dtype), g.to(q.dtype), q, space)
    flat = torch.linalg.vector_norm(u, dim=-1) <= FLAT * torch.linalg.vector_norm(g, dim=-1)
    return value, u, flat


def ascend(task: TaskMap, tgt: Tensor, criterion, q: Tensor, space: JointSpace, settings: AscentSettings,
           free: FreeTest | None = None, residual: Tensor | None = None, periodic: Tensor | None = None,
           respect_limits: bool | None = None, owner: Tensor | None = None) -> AscentResult:
    """Ascend ``criterion`` from rows ``q: (B, n)`` that lie on the manifold (exact, inside ``space``, free).

    ``tgt: (B, value_dim)`` the checked target of each row; ``free``: ``q (B, n) -> (free (B,), clearance (B,) or
    None)`` (:mod:`.free`) or None;
    ``residual``: ``(B,)`` residual norms of ``q`` (recomputed when None); ``periodic`` / ``respect_limits``: the
    joint space handed to the solver (the one ``space`` was resolved from); ``owner``: ``(B,)`` long, the target
    of each row: a row held back by a collision whose value plus twice what its step could gain stays below the best
    row of its target stops (it cannot become that target's optimum; its value is then its component's within that
    bound).
    """
    value, u, flat = _tangent(task, criterion, q, tgt, space)
    if residual is None:
        residual = torch.linalg.vector_norm(task.linearize(q, tgt)[0], dim=-1)
    st = _Rows(q, value, u, residual, settings.initial_step)
    st.flat, st.owner = flat, owner
    if free is not None:
        st.clear = free(q)[1]
    it = 0
    for it in range(1, settings.max_iterations + 1):
        moving = (st.length >= settings.step_tol) & ~st.flat
        if not bool(moving.any()):
            it -= 1
            break
        _iterate(task, tgt, criterion, st, moving.nonzero()[:, 0], space, settings, free, periodic, respect_limits)
    return AscentResult(st.q, st.value, st.residual, it, st.accepted)


def _peak(c0: Tensor, s0: Tensor, c1: Tensor, s1: Tensor, L: Tensor) -> tuple[Tensor, Tensor]:
    """Where the criterion peaks along a step of length ``L`` (from its start), from the values ``c0, c1`` and slopes
    ``s0 > 0, s1`` at its ends, and whether that is a kink: the secant of the slopes (exact on a quadratic), or,
    where the values do not fit a smooth model (the trapezoid rule is off by more than a tenth of the slope change
    times ``L``: a minimum of criteria switching), the crossing of the two tangent lines (exact on a kink).
    ``inf`` where the slope grows (no peak ahead)."""
    drop = s0 - s1
    secant = torch.where(drop > 0, s0 * L / drop.clamp_min(1e-300), torch.inf)
    kink = (drop > 0) & ((c1 - c0 - 0.5 * (s0 + s1) * L).abs() > 0.1 * drop * L)
    lines = (c1 - c0 - s1 * L) / drop.clamp_min(1e-300)
    return torch.where(kink, lines, secant), kink


def _iterate(task: TaskMap, tgt: Tensor, criterion, st: _Rows, rows: Tensor, space: JointSpace,
             settings: AscentSettings, free: FreeTest | None, periodic, respect_limits) -> None:
    """One trial step of the ``rows`` of ``st`` (kept or shortened in place)."""
    q0, u0, L, c0 = st.q[rows], st.u[rows], st.length[rows], st.value[rows]
    s0 = torch.linalg.vector_norm(u0, dim=-1)
    direction = u0 / s0[:, None]
    ref = retract(task, tgt[rows], q0, direction, L, space, settings.tol, settings.solver_iterations, periodic,
                  respect_limits)
    ok, d1 = ref.converged, None
    if free is not None and bool(ok.any()):
        f, d1 = free(ref.q)
        ok = ok & f
    value, u, flat = _tangent(task, criterion, ref.q, tgt[rows], space)
    take = ok & (value > c0)
    s1 = (u * direction).sum(-1)  # the slope along the step at its end
    peak, kink = _peak(c0, s0, value, s1, L)
    beyond = torch.where(torch.isfinite(peak), (peak - L).abs(), 2 * L).clamp(max=2 * L)
    kept = torch.where(beyond * s1.abs() * 0.5 <= settings.value_tol * value.abs().clamp_min(1e-12), 0.0, beyond)
    shorter = torch.where(ok & torch.isfinite(peak), torch.minimum(peak.clamp_min(0.05 * L),
                                                                   torch.where(kink, 0.95, 0.5) * L), 0.5 * L)
    if d1 is not None and st.clear is not None:  # blocked: aim at the boundary the clearances interpolate
        d0 = st.clear[rows]
        frac = (d0 / (d0 - d1).clamp_min(1e-300)).clamp(0.05, 0.9)
        aimed = torch.where((d0 > 0) & (d1 < d0), frac, 0.5) * L
        shorter = torch.where(ref.converged & ~ok, aimed, shorter)
    tol = torch.where(ok, settings.value_tol, settings.boundary_tol) * c0.abs().clamp_min(1e-12)
    shorter = torch.where(shorter * s0 * torch.where(ok, 0.5, 1.0) <= tol, 0.0, shorter)
    if st.owner is not None:  # blocked rows that cannot catch up with their target's best row stop
        best = torch.full_like(st.value, -torch.inf).scatter_reduce(0, st.owner, st.value, reduce="amax")
        behind = c0 + 2.0 * s0 * L < best[st.owner[rows]]
        shorter = torch.where(ref.converged & ~ok & behind, 0.0, shorter)
    st.length[rows] = torch.where(take, kept.clamp(max=settings.max_step), shorter)
    idx = rows[take]
    st.q[idx], st.value[idx], st.u[idx], st.flat[idx] = ref.q[take], value[take], u[take], flat[take]
    st.residual[idx] = ref.residual_norm[take]
    if st.clear is not None and d1 is not None:
        st.clear[idx] = d1[take]
    st.accepted[idx] += 1
