"""Densification on the manifold: waypoints inserted between waypoints and projected back by Newton.

A path is a list of waypoints ``q (K, n)`` with an increasing parameter ``s (K,)`` and a rule
``target_at(s) -> (P, value_dim)`` for the task value held at ``s`` (a constant for a self-motion, the
interpolated target for a task path). A segment whose joint-space gap exceeds ``max_gap`` (or, with
``between_tol``, whose chord midpoint has a residual above it) gets interior points on its chord, at
evenly spaced parameters, each projected onto ``f(q) = target_at(s)`` by the minimum-norm Newton
correction (the shared solver, rule ``"freeze"``, no damping, joint limits kept by ``space.constrain``),
which moves a chord point orthogonally to the manifold's tangent and so keeps it between its
neighbours. Rounds repeat until every gap is small enough. A segment fails (its index into the
coarse path is reported) when a projection does not converge, jumps farther than the segment is
long, or the rounds run out.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, cast

import numpy as np
import torch

from ..arrays import NumpyOps, kernel_for
from ..solvers import DampedStep, LimitAware, solve
from ..solvers import rows as row_kernel
from ..space import JointSpace

Tensor = torch.Tensor
TargetAt = Callable[[Tensor], Tensor]

_NEWTON = DampedStep(damping=0.0)


def project_rows(task, q: Tensor, target: Tensor, tol: float, space: JointSpace, max_iter: int = 25
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """Minimum-norm Newton projection of ``q: (B, n)`` onto ``f(q) = target`` (``(1 or B, value_dim)``, checked).

    Joint limits enforced by ``space`` are kept (see :class:`LimitAware`). Returns ``q (B, n)``,
    ``residual_norm (B,)`` and ``converged (B,)``. Rows already within ``tol`` are returned unchanged. The loop
    runs on the task's kernel (:func:`~torch_manifold.arrays.kernel_for`: numpy arrays when the task offers a
    numpy kernel, as the samplers do); up to :data:`~torch_manifold.solvers.rows.ROW_BY_ROW_MAX` rows on numpy go
    row by row (:func:`~torch_manifold.solvers.rows.newton_rows`, the same iteration without the batched loop's
    bookkeeping).
    """
    if q.shape[0] == 0:
        return q, q.new_zeros(0), torch.ones(0, dtype=torch.bool, device=q.device)
    kernel = kernel_for(task)
    xspace = space.for_arrays(kernel.xp)
    x, t = kernel.array(space.constrain(q)), kernel.array(target)
    if kernel.xp is NumpyOps and q.shape[0] <= row_kernel.ROW_BY_ROW_MAX:
        x, rn, converged = row_kernel.newton_rows(kernel.linearize, x, t, tol, max_iter, xspace)
    else:
        solver_task = LimitAware(kernel, xspace) if space.enforces_limits else kernel
        res = solve(solver_task, x, t, tol, max_iter, _NEWTON, rule="freeze", wrap=xspace.constrain)
        x, rn, converged = res.q, res.residual_norm, res.converged
    return kernel.tensor(x, q), kernel.tensor(rn, q), kernel.tensor(converged, q)


def track_rows(task, q: Tensor, targets: Tensor, tol: float, space: JointSpace, max_iter: int = 25) -> Tensor:
    """Sequential Newton continuation of ``q: (n,)`` along checked ``targets: (T, value_dim)``: ``(T', n)``, row 0
    ``q`` and row ``t`` the projection (:func:`project_rows`) of row ``t - 1`` onto ``targets[t]``, stopping before the
    first target it does not reach. On a numpy kernel the whole loop stays on arrays (one conversion each way, not
    one per target); elsewhere it calls :func:`project_rows` target by target (its reference twin)."""
    kernel = kernel_for(task)
    if kernel.xp is not NumpyOps:
        out = [q]
        for t in range(1, targets.shape[0]):
            x, _, ok = project_rows(task, out[-1][None], targets[t:t + 1], tol, space, max_iter)
            if not bool(ok[0]):
                break
            out.append(x[0])
        return torch.stack(out)
    xspace, family = space.for_arrays(kernel.xp), kernel.array(targets)
    rows = [kernel.array(q[None])]
    for t in range(1, targets.shape[0]):
        row, _, reached = row_kernel.newton_rows(kernel.linearize, cast(np.ndarray, xspace.constrain(rows[-1])),
                                                 family[t:t + 1], tol, max_iter, xspace)
        if not reached[0]:
            break
        rows.append(row)
    return kernel.tensor(kernel.xp.concat(rows, 0), q)


def residual_norms(task, q: Tensor, target: Tensor) -> Tensor:
    """``||r(q)|| (B,)`` for ``q: (B, n)`` against a checked ``target (1 or B, value_dim)`` (no autograd)."""
    if q.shape[0] == 0:
        return q.new_zeros(0)
    with torch.no_grad():
        return torch.linalg.vector_norm(task.linearize(q, target)[0], dim=-1)


@dataclass
class Densified:
    """Output of :func:`densify_path`.

    Attributes:
        q: ``(T, n)`` waypoints; s: ``(T,)`` their parameters; residual_norm: ``(T,)`` against ``target_at(s)``.
        bad_segments: indices ``k`` of coarse segments ``[s_k, s_{k+1}]`` that could not be densified.
        max_gap: largest gap between consecutive waypoints.
        max_between_residual: largest residual at the chord midpoints (against the midpoint target).
        rounds: insertion rounds run.
    """

    q: Tensor
    s: Tensor
    residual_norm: Tensor
    bad_segments: list[int]
    max_gap: float
    max_between_residual: float
    rounds: int


def _gaps(q: Tensor, space: JointSpace) -> Tensor:
    return torch.linalg.vector_norm(space.wrap(torch.diff(q, dim=0)), dim=-1)


def _midpoints(q: Tensor, s: Tensor, space: JointSpace) -> tuple[Tensor, Tensor]:
    return space.wrap(q[:-1] + 0.5 * space.wrap(q[1:] - q[:-1])), 0.5 * (s[:-1] + s[1:])


def midpoint_residuals(task, target_at: TargetAt, q: Tensor, s: Tensor, space: JointSpace) -> Tensor:
    """Residual ``(T - 1,)`` at the chord midpoint of every segment of ``q: (T, n)``, against ``target_at``."""
    if q.shape[0] < 2:
        return q.new_zeros(0)
    mid, smid = _midpoints(q, s, space)
    return residual_norms(task, mid, target_at(smid))


def _pieces(task, target_at: TargetAt, q: Tensor, s: Tensor, max_gap: float, between_tol: float | None,
            space: JointSpace) -> tuple[Tensor, Tensor | None]:
    """Equal parts ``(T - 1,)`` each segment must be cut into this round (1 = keep it), and the chord midpoints'
    residuals ``(T - 1,)`` when ``between_tol`` asked for them."""
    gaps = _gaps(q, space)
    pieces = torch.ceil(gaps / max_gap).long().clamp_min(1)
    mids = None
    if between_tol is not None:
        mids = midpoint_residuals(task, target_at, q, s, space)
        pieces = torch.where((pieces == 1) & (mids > between_tol), 2, pieces)
    return pieces, mids


def densify_path(task, target_at: TargetAt, q: Tensor, s: Tensor, space: JointSpace, max_gap: float, tol: float,
                 between_tol: float | None = None, max_rounds: int = 12) -> Densified:
    """Insert projected waypoints until consecutive ones are at most ``max_gap`` apart (module docstring).

    ``q: (K, n)`` coarse waypoints already on their manifolds, ``s: (K,)`` strictly increasing parameters with
    ``s = 0, 1, ..., K - 1`` at the coarse waypoints (so a point's coarse segment is ``floor(s)``).
    """
    bad: set[int] = set()
    rounds = 0
    mids: Tensor | None = None  # midpoint residuals of the current q, when the last _pieces computed them
    for rounds in range(1, max_rounds + 1):  # noqa: B007  (the count is reported)
        pieces, mids = _pieces(task, target_at, q, s, max_gap, between_tol, space)
        seg = torch.floor(s[:-1]).long()
        if bad:  # segments already given up are not cut again
            pieces = torch.where(torch.isin(seg, torch.tensor(sorted(bad), device=seg.device)), 1, pieces)
        if not bool((pieces > 1).any()):
            break
        new_q, new_s, new_seg, jump = _chord_points(q, s, pieces, space)
        proj, rn, ok = project_rows(task, new_q, target_at(new_s), tol, space)
        moved = torch.linalg.vector_norm(space.wrap(proj - new_q), dim=-1)
        failed = ~ok | (moved > jump)
        bad.update(new_seg[failed].unique().tolist())
        keep = ~failed
        order = torch.argsort(torch.cat((s, new_s[keep])))
        q = torch.cat((q, proj[keep]))[order]
        s = torch.cat((s, new_s[keep]))[order]
    else:
        pieces, mids = _pieces(task, target_at, q, s, max_gap, between_tol, space)
        bad.update(torch.floor(s[:-1]).long()[pieces > 1].unique().tolist())
    rn_all = residual_norms(task, q, target_at(s))
    gaps = _gaps(q, space)
    if mids is None:
        mids = midpoint_residuals(task, target_at, q, s, space)
    return Densified(q, s, rn_all, sorted(bad), float(gaps.max()) if gaps.numel() else 0.0,
                     float(mids.max()) if mids.numel() else 0.0, rounds)


def _chord_points(q: Tensor, s: Tensor, pieces: Tensor, space: JointSpace
                  ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Interior chord points of the segments with ``pieces > 1``: ``q (P, n)``, ``s (P,)``, coarse segment
    ``(P,)`` and the largest allowed projection move ``(P,)`` (the segment's length)."""
    from .collision import segment_points

    pts, owner = segment_points(q[:-1], q[1:], pieces, space)
    inner = (pieces - 1).clamp_min(0)
    first = torch.cumsum(inner, 0) - inner
    k = torch.arange(owner.numel(), device=q.device) - first[owner] + 1
    frac = k.to(q.dtype) / pieces[owner].to(q.dtype)
    new_s = s[:-1][owner] + frac * (s[1:] - s[:-1])[owner]
    jump = _gaps(q, space)[owner]
    return pts, new_s, torch.floor(s[:-1]).long()[owner], jump
