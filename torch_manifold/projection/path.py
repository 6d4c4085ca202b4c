"""Discretized motions from distant configurations to the manifold (the paper's Fig. 5 red lines)."""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import torch

from ..errors import ManifoldError
from ..field import Field, FieldQuery, check_device, field_batch, query_finite, select_query, working_dtype
from ..space import resolve_space
from ..tasks.base import TaskMap
from ..validation import check_positive
from .compat import renamed_attribute
from .status import RowVerdict, field_outcome, final_status, status_names

Tensor = torch.Tensor


@dataclass
class ManifoldPath:
    """Paths of :func:`path_to_manifold`, one per start, padded to a common length.

    Attributes:
        points: ``(B, T, n)`` waypoints; row ``b`` is valid up to ``lengths[b]`` and repeats its final
            point after that.
        lengths: ``(B,)`` long, number of waypoints per path (start included): ``accepted_steps + 1``.
        distance: ``(B,)`` field distance at each path's final point.
        converged: ``(B,)`` bool, the stated criterion at the final point: with a task, its residual norm
            ``<= task_tol`` inside the task's enforced joint limits (else status ``"out_of_limits"``); without one,
            ``field_converged``.
        residual_norm: ``(B,)`` task residual norm at the final point when a task was given.
        field_converged: ``(B,)`` bool, final field distance ``<= tol`` (and not beyond the field's reach).
        verdict: the masks behind :attr:`status_code` (:class:`~torch_manifold.projection.status.RowVerdict`);
            status ``"stalled"`` means the retried step fell below ``min_step``.
    """

    points: Tensor
    lengths: Tensor
    distance: Tensor
    converged: Tensor
    residual_norm: Tensor | None = None
    field_converged: Tensor | None = None
    verdict: RowVerdict | None = field(default=None, repr=False)

    @property
    def status_code(self) -> Tensor:
        """``(B,)`` long codes into :data:`~torch_manifold.projection.status.STATUSES`."""
        if self.verdict is None:
            raise ManifoldError("this ManifoldPath carries no statuses")
        return self.verdict.codes()

    @property
    def accepted_steps(self) -> Tensor:
        """``(B,)`` number of steps taken per path."""
        return self.lengths - 1

    @property
    def steps(self) -> Tensor:
        """Deprecated name of :attr:`accepted_steps`."""
        renamed_attribute("ManifoldPath", "steps", "accepted_steps")
        return self.accepted_steps

    @property
    def status(self) -> list[str] | str:
        """Per-path status names (see :mod:`torch_manifold.projection.status`)."""
        return status_names(self.status_code)

    @property
    def end(self) -> Tensor:
        """``(B, n)`` final point of each path."""
        return self.points[:, -1]

    def path(self, i: int) -> Tensor:
        """Path ``i`` as a ``(T_i, n)`` tensor."""
        return self.points[i, : int(self.lengths[i])]

    def as_list(self) -> list[Tensor]:
        """All paths as a list of ``(T_i, n)`` tensors."""
        return [self.path(i) for i in range(len(self))]

    def __len__(self) -> int:
        return self.points.shape[0]

    def __iter__(self) -> Iterator[Tensor]:
        return iter(self.as_list())


@dataclass
class _Walk:
    """State of the walk: rows ``q (B, n)``, the query there, per-row step ``h``, finished and stalled rows."""

    q: Tensor
    res: FieldQuery
    h: Tensor
    done: Tensor
    stalled: Tensor


def _advance(field: Field, w: _Walk, tol: float, min_step: float) -> Tensor:
    """One step of every unfinished row (in place on ``w``); returns the ``(B,)`` mask of rows that moved."""
    d, g, gd = w.res.distance, w.res.gradient, w.res.distance_gradient
    gnorm, gdnorm = g.norm(dim=-1), gd.norm(dim=-1)
    movable = ~w.done & (gnorm > torch.finfo(gnorm.dtype).tiny) & torch.isfinite(d)
    direction = g / torch.where(movable, gnorm, torch.ones_like(gnorm)).unsqueeze(-1)
    # Gauss-Newton distance estimate; beyond the field's distance cap (grad d = 0) take full steps
    has_gd = gdnorm > torch.finfo(gdnorm.dtype).tiny
    remaining = torch.where(has_gd, d / torch.where(has_gd, gdnorm, torch.ones_like(gdnorm)), w.h)
    length = torch.where(movable, torch.minimum(remaining, w.h), torch.zeros_like(d))
    q_try = w.q + length.unsqueeze(-1) * direction
    res_try = query_finite(field, q_try)
    progress = (res_try.distance < d) | ((res_try.distance == d) & (res_try.phi > w.res.phi))
    accept = movable & progress
    w.q = torch.where(accept.unsqueeze(-1), q_try, w.q)
    w.res = select_query(accept, res_try, w.res)
    w.h = torch.where(accept | ~movable, w.h, 0.5 * w.h)
    too_short = w.h < min_step
    w.stalled = w.stalled | (~w.done & too_short)
    w.done = w.done | ~movable | too_short | (w.res.distance <= tol)
    return accept


def path_to_manifold(
    field: Field,
    q0: Tensor,
    step_size: float = 0.05,
    tol: float = 1e-4,
    max_steps: int = 1000,
    min_step: float = 1e-6,
    task: TaskMap | None = None,
    target: Tensor | None = None,
    task_tol: float = 1e-6,
) -> ManifoldPath:
    """Follow the field from ``q0: (B, n)`` (or ``(n,)``) to the manifold with fixed joint-space steps.

    Each step moves ``min(step_size, s)`` along the unit direction that increases ``phi``
    (``g / |g|``, equivalently ``-grad d / |grad d|``), where ``s = d / |grad d|`` is the
    Gauss-Newton distance estimate of :mod:`torch_manifold.projection.step`: far away the path advances
    at constant speed, and the last step lands on the field's zero level instead of overshooting.
    Beyond the field's distance cap (``ManifoldGP`` clamps ``d`` and zeroes ``grad d`` there) the path
    keeps following ``g`` at full steps while ``phi`` grows. A path ends when its field distance is
    ``<= tol``, or after ``max_steps`` (an iteration count; ``step_size`` is a length); a step that makes no
    progress (smaller ``d``, or larger ``phi`` where ``d`` is capped) is retried at half the length, and the
    path also ends when that length falls below ``min_step``.

    Returns a :class:`ManifoldPath`; its ``points`` are waypoints in joint space, suitable as a
    joint-space trajectory whose consecutive waypoints are at most ``step_size`` apart (continuous: a periodic
    joint is not wrapped along the path, so a path that crosses ``+-pi`` leaves ``[-pi, pi)`` the short way
    round; with a task, an end point outside its enforced joint limits is not converged). float16/bfloat16
    ``q0`` are walked in float32 and returned in their dtype; an empty batch gives empty paths.
    """
    step_size, tol = check_positive(step_size, "step_size"), check_positive(tol, "tol")
    task_tol, min_step = check_positive(task_tol, "task_tol"), check_positive(min_step, "min_step")
    max_steps = int(max_steps)
    if max_steps < 1:
        raise ManifoldError(f"max_steps must be >= 1, got {max_steps}")
    if (task is None) != (target is None):
        raise ManifoldError("task and target must be given together")
    qb, _, n = field_batch(field, q0, "q0")
    if task is not None:
        if task.n != n:
            raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
        check_device(qb, task.device, "q0", "the task")
    with torch.no_grad():
        q = qb.detach().to(working_dtype(qb.dtype))
        res = query_finite(field, q)
        w = _Walk(q, res, torch.full_like(res.distance, step_size), res.distance <= tol,
                  torch.zeros_like(res.distance, dtype=torch.bool))
        points, moved = [q], [torch.ones_like(w.done)]
        for _ in range(max_steps):
            if bool(w.done.all()):
                break
            accept = _advance(field, w, tol, min_step)
            if bool(accept.any()):
                points.append(w.q)
                moved.append(accept)
        lengths = torch.stack(moved, dim=1).long().sum(1)
        pts = _compact(torch.stack(points, dim=1), torch.stack(moved, dim=1), lengths).to(qb.dtype)
        return _finish(field, pts, lengths, w, tol, task, target, task_tol)


def _finish(field: Field, pts: Tensor, lengths: Tensor, w: _Walk, tol: float, task: TaskMap | None,
            target: Tensor | None, task_tol: float) -> ManifoldPath:
    """The :class:`ManifoldPath` of a finished walk, judged at the returned end points."""
    end = pts[:, -1]
    res = w.res if end.dtype == w.q.dtype else query_finite(field, end.to(w.q.dtype))
    d = res.distance
    cap = getattr(field, "max_distance", None)
    verdict = field_outcome(d, res.gradient, d, tol, None if cap is None else float(cap), w.stalled)
    met, residual_norm, inside = verdict.field_converged, None, None
    if task is not None and target is not None:
        if end.shape[0] == 0:
            residual_norm = torch.zeros(0, dtype=task.dtype, device=end.device)
        else:
            residual_norm = task.residual(end, target).norm(dim=-1)
        met = residual_norm <= task_tol
        space = resolve_space(task)
        inside = space.inside(end) if space.enforces_limits else None
    converged, verdict = final_status(met, None, verdict, inside)
    return ManifoldPath(pts, lengths, d.to(end.dtype), converged, residual_norm, verdict.field_converged, verdict)


def _compact(points: Tensor, moved: Tensor, lengths: Tensor) -> Tensor:
    """Per row, keep the waypoints where the row moved (``moved: (B, T)``), in order, padded with the end."""
    order = torch.sort((~moved).to(torch.int8), dim=1, stable=True).indices  # moved entries first
    out = torch.gather(points, 1, order.unsqueeze(-1).expand_as(points))
    T = int(lengths.max()) if lengths.numel() else 1
    out = out[:, :T]
    end = torch.gather(out, 1, (lengths - 1).view(-1, 1, 1).expand(-1, 1, out.shape[-1]))
    valid = torch.arange(T, device=points.device).unsqueeze(0) < lengths.unsqueeze(1)
    return torch.where(valid.unsqueeze(-1), out, end)
