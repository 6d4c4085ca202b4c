"""Iterated, safeguarded projection onto a field's manifold, with honest per-row results.

:func:`project` repeats the step of :mod:`.step` up to ``max_steps`` times. A step that makes no progress by
the field's own measure is not taken and its row stops (the "no progress" stop): the distance-based steps
must reduce ``d`` (or, where ``d`` is flat - capped far away, 0 inside ``phi >= 1`` - increase ``phi``), so they
never increase the distance; the mean-shift step, an ascent on ``log phi``, must increase ``phi`` or shorten
the next step at an unchanged ``phi`` (up to round-off), so it never lowers ``phi`` beyond round-off.
A row is done when its measure (``d``, or the mean-shift step length) is ``<= tol``. The field's answer can
then seed the task's own Gauss-Newton (:func:`.refine.refine_to_task`), and every row gets a status
(:mod:`.status`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import torch

from ..errors import ManifoldError
from ..field import Field, FieldQuery, check_device, field_batch, query_finite, select_query, working_dtype
from ..space import JointSpace, resolve_space
from ..tasks.base import TaskMap
from ..validation import check_positive
from .compat import renamed_argument, renamed_attribute
from .refine import refine_to_task
from .status import CollisionTest, RowVerdict, check_free, field_outcome, final_status, status_code, status_names
from .step import check_method, method_lengthscale, resolve_method, step_from_query, step_measure

Tensor = torch.Tensor

#: relative change of ``phi``, in units of the working dtype's eps, below which a mean-shift step counts as
#: leaving ``phi`` unchanged (a float32 query of ``phi ~ 1`` carries round-off of a few 1e-6).
PHI_ROUND_OFF = 256.0


@dataclass
class ProjectionResult:
    """Output of :func:`project` (the batch dimension is dropped for a single ``(n,)`` query).

    Attributes:
        q: ``(B, n)`` projected configurations (refined ones when ``refine=True``; with a task, wrapped to
            ``[-pi, pi)`` on its periodic joints).
        distance: ``(B,)`` field distance at the field-projected point (before refinement).
        accepted_steps: ``(B,)`` long, field steps accepted per row.
        converged: ``(B,)`` bool, the stated criterion at ``q``: with a task, ``residual_norm <= task_tol``
            (``<= refine_tol`` with refinement) at a row inside the task's enforced joint limits; without one,
            ``field_converged``; and free where a collision test was given.
        residual_norm: ``(B,)`` task residual norm at ``q`` when a task was given, else ``None``.
        field_converged: ``(B,)`` bool, the field's own criterion at the field-projected point: distance
            ``<= tol`` (mean-shift: or step length ``<= tol``), not beyond the field's reach, not flat.
        free: ``(B,)`` bool result of the collision test at ``q``, ``None`` without one.
        verdict: the masks behind :attr:`status_code` (:class:`~.status.RowVerdict`), built into codes on use.
    """

    q: Tensor
    distance: Tensor
    accepted_steps: Tensor
    converged: Tensor
    residual_norm: Tensor | None = None
    field_converged: Tensor | None = None
    free: Tensor | None = None
    verdict: RowVerdict | None = field(default=None, repr=False)

    @property
    def status_code(self) -> Tensor:
        """``(B,)`` long codes into :data:`~torch_manifold.projection.status.STATUSES`."""
        if self.verdict is None:
            raise ManifoldError("this ProjectionResult carries no statuses")
        return self.verdict.codes()

    @property
    def status(self) -> list[str] | str:
        """Per-row status names (one string for a single query); see :mod:`torch_manifold.projection.status`."""
        return status_names(self.status_code)

    def has_status(self, name: str) -> Tensor:
        """``(B,)`` bool mask of rows whose status is ``name``."""
        return self.status_code == status_code(name)

    @property
    def steps(self) -> Tensor:
        """Deprecated name of :attr:`accepted_steps`."""
        renamed_attribute("ProjectionResult", "steps", "accepted_steps")
        return self.accepted_steps

    def __len__(self) -> int:
        return self.q.shape[0] if self.q.dim() == 2 else 1


class _FieldRun(NamedTuple):
    """Rows after the field iteration: ``q (B, n)``, the query there, its measure, accepted steps, stalled rows."""

    q: Tensor
    res: FieldQuery
    measure: Tensor
    accepted: Tensor
    stalled: Tensor


def _progress(res: FieldQuery, res_try: FieldQuery, m: Tensor, m_try: Tensor, ascent: bool) -> Tensor:
    """``(B,)`` rows where the trial point is better by the field's own measure.

    Mean-shift (``ascent``) climbs ``log phi``: progress is a larger ``phi``, or a shorter next step at a ``phi``
    equal to round-off (``PHI_ROUND_OFF`` relative to the working dtype's eps). Near the ridge the gain in ``phi``
    is second order in the step and drowns in a float32 query's round-off, so the step length decides there;
    far from the samples the steps lengthen as ``phi`` grows, so a shorter step cannot be demanded everywhere.
    The distance-based steps descend ``d``: progress is a smaller ``d``, or, where ``d`` is flat (capped far away,
    0 inside ``phi >= 1``), a larger ``phi``.
    """
    if ascent:
        floor = res.phi * (1.0 - PHI_ROUND_OFF * torch.finfo(res.phi.dtype).eps)
        return (res_try.phi > res.phi) | ((m_try < m) & (res_try.phi >= floor))
    return (m_try < m) | ((m_try == m) & (res_try.phi > res.phi))


def _iterate(field: Field, q: Tensor, max_steps: int, method: str, tol: float,
             max_step_length: float | None) -> _FieldRun:
    """Safeguarded iteration from ``q: (B, n)`` (in the working dtype): steps that do not progress are refused."""
    l = method_lengthscale(field, method)
    res = query_finite(field, q)
    m = step_measure(res, l)
    done = m <= tol
    stalled = torch.zeros_like(done)
    accepted = torch.zeros(q.shape[0], dtype=torch.long, device=q.device)
    for _ in range(max_steps):
        if bool(done.all()):
            break
        delta = step_from_query(res, method, max_step_length, l)
        q_try = q + torch.where(done.unsqueeze(-1), torch.zeros_like(delta), delta)
        res_try = query_finite(field, q_try)
        m_try = step_measure(res_try, l)
        accept = ~done & _progress(res, res_try, m, m_try, l is not None)
        q = torch.where(accept.unsqueeze(-1), q_try, q)
        res = select_query(accept, res_try, res)
        m = torch.where(accept, m_try, m)
        accepted = accepted + accept.long()
        stalled = stalled | (~done & ~accept)
        done = done | ~accept | (m <= tol)
    return _FieldRun(q, res, m, accepted, stalled)


def _at_caller_precision(field: Field, run: _FieldRun, dtype: torch.dtype, method: str, tol: float) -> _FieldRun:
    """``run`` rounded to the caller's lower precision and re-queried there, so its distance describes the
    returned point; rows whose criterion the rounding broke count as stalled."""
    x = run.q.to(dtype)
    res = query_finite(field, x.to(run.q.dtype))
    m = step_measure(res, method_lengthscale(field, method))
    lost = ((run.measure <= tol) | (run.res.distance <= tol)) & ~((m <= tol) | (res.distance <= tol))
    return _FieldRun(x, res, m, run.accepted, run.stalled | lost)


def _field_run(field: Field, qb: Tensor, max_steps: int, method: str, tol: float,
               max_step_length: float | None) -> tuple[_FieldRun, RowVerdict]:
    """The field iteration from validated ``qb: (B, n)`` and the field's verdict on its rows: the field's own
    ``iterate_projection`` (a compiled twin of :func:`_iterate`, :mod:`torch_manifold.field`) where it serves the
    call, else the torch loop (rounded to the caller's precision below float32)."""
    dtype = working_dtype(qb.dtype)
    own = getattr(field, "iterate_projection", None) if dtype is qb.dtype else None
    it = None if own is None else own(qb, method, max_steps, tol, max_step_length)
    if it is not None:
        return (_FieldRun(it.q, it.query, it.measure, it.accepted, it.stalled),
                RowVerdict(it.field_converged, it.near, it.on, it.moving, it.stalled))
    work = qb if dtype is qb.dtype else qb.to(dtype)
    run = _iterate(field, work, max_steps, method, tol, max_step_length)
    if run.q.dtype != qb.dtype:
        run = _at_caller_precision(field, run, qb.dtype, method, tol)
    cap = getattr(field, "max_distance", None)
    return run, field_outcome(run.res.distance, run.res.gradient, run.measure, tol,
                              None if cap is None else float(cap), run.stalled)


def _check_arguments(max_steps: int, refine: bool, task: TaskMap | None, target: Tensor | None) -> int:
    max_steps = int(max_steps)
    if max_steps < 0 or (max_steps == 0 and not refine):
        raise ManifoldError(f"max_steps must be >= 1 (or 0 with refine=True), got {max_steps}")
    if (task is None) != (target is None):
        raise ManifoldError("task and target must be given together")
    if refine and task is None:
        raise ManifoldError("refine=True needs the task map and target (task=..., target=...)")
    return max_steps


@dataclass
class _TaskOutcome:
    """The returned rows judged on the task: ``q (B, n)`` (wrapped on periodic joints), ``residual_norm (B,)``,
    ``met (B,)`` (the residual criterion) and ``inside (B,)`` (within the enforced limits; ``None`` where the task's
    space enforces none)."""

    q: Tensor
    residual_norm: Tensor
    met: Tensor
    inside: Tensor | None


def _task_outcome(task: TaskMap, target: Tensor, q: Tensor, refine: bool, task_tol: float, refine_tol: float,
                  refine_iterations: int, space: JointSpace) -> _TaskOutcome:
    """The returned rows: refined inside ``space``, or the field's answer wrapped and checked against the task."""
    if refine:
        ref = refine_to_task(task, target, q, tol=refine_tol, max_iterations=refine_iterations,
                             respect_limits=space.enforces_limits, periodic=space.periodic)
        x, rn, met = ref.q, ref.residual_norm, ref.residual_norm <= refine_tol
    else:
        x = space.wrap_outside(q)
        with torch.no_grad():
            if x.shape[0] == 0:
                rn = torch.zeros(0, dtype=task.dtype, device=x.device)
            else:
                rn = task.residual(x.detach(), target).norm(dim=-1)
        met = rn <= task_tol
    inside = space.inside(x.detach()) if space.enforces_limits else None
    return _TaskOutcome(x, rn, met, inside)


def project(
    field: Field,
    q: Tensor,
    max_steps: int = 1,
    task: TaskMap | None = None,
    target: Tensor | None = None,
    refine: bool = False,
    method: str = "auto",
    tol: float = 1e-6,
    max_step_length: float | None = None,
    refine_tol: float = 1e-10,
    refine_iterations: int = 30,
    task_tol: float = 1e-6,
    collision: CollisionTest | None = None,
    *,
    steps: int | None = None,
    max_step: float | None = None,
    respect_limits: bool | None = None,
    periodic: Tensor | bool | None = None,
) -> ProjectionResult:
    """Project ``q: (B, n)`` (or ``(n,)``) onto the manifold encoded by ``field``.

    Up to ``max_steps`` projection steps (formulas: :mod:`torch_manifold.projection.step`) with a per-row
    stopping rule: a row stops when the field's measure is ``<= tol`` or when a step makes no progress (the
    step is then not taken; see the module docstring). With ``refine=True`` the field's answer seeds the task's
    own Gauss-Newton (:func:`refine_to_task`) so that ``|f(q) - p*| <= refine_tol``. Every row gets a status
    (:attr:`ProjectionResult.status`); ``converged`` means the stated criterion holds at the returned ``q``.

    The field steps are differentiable (autograd through the field query); refinement is not. float16 and
    bfloat16 ``q`` are computed in float32 and returned (and judged) in their own dtype; integer ``q`` in the
    field's dtype; an empty batch gives an empty result.

    Args:
        field: a fitted field (``ManifoldGP``), see :mod:`torch_manifold.field`.
        q: starting configurations.
        max_steps: most field steps per row (>= 1; 0 only with refinement); ``steps=`` is its deprecated name.
        task, target: the task map and target defining the exact manifold (for refinement and residuals).
        refine: run the exact refinement after the field steps.
        method: ``"auto"`` (default), ``"gauss_newton"``, ``"field"`` (the paper's step) or ``"mean_shift"``.
        tol: field distance (mean-shift: step length) at which a row stops.
        max_step_length: optional cap on the joint-space length of one step (``max_step=`` deprecated).
        refine_tol, refine_iterations: refinement tolerance on the residual norm and iteration cap.
        task_tol: residual norm at which an unrefined row counts as converged when a task is given.
        collision: optional test ``q: (B, n) -> (B,)`` bool (``True`` = free, e.g. ``CollisionModel.is_free``)
            applied at the returned rows; rows that are not free are not converged (status ``"in_collision"``).
        respect_limits, periodic: the task's configuration space (:func:`torch_manifold.space.resolve_space`;
            default the task's own). With a task every returned row is wrapped to ``[-pi, pi)`` on its periodic
            joints; refinement keeps every iterate inside the enforced limits, and an unrefined row outside
            them is not converged (status ``"out_of_limits"``).

    Raises:
        ManifoldError: ``q`` of the wrong dimension, device or with NaN, unknown ``method``, ``refine``
            without a task, a collision test with a malformed answer; ``NotFittedError`` for an unfitted field.
    """
    max_steps = _check_arguments(renamed_argument(steps, max_steps, 1, "steps", "max_steps", "project"),
                                 refine, task, target)
    check_method(method)
    tol, task_tol = check_positive(tol, "tol"), check_positive(task_tol, "task_tol")
    max_step_length = renamed_argument(max_step, max_step_length, None, "max_step", "max_step_length", "project")
    if max_step_length is not None:
        max_step_length = check_positive(max_step_length, "max_step_length")
    qb, single, n = field_batch(field, q)
    method = resolve_method(field, method)
    if task is not None:
        if task.n != n:
            raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
        check_device(qb, task.device, "q", "the task")
    run, verdict = _field_run(field, qb, max_steps, method, tol, max_step_length)
    qp, residual_norm, met, inside = run.q, None, verdict.field_converged, None
    if task is not None and target is not None:
        space = resolve_space(task, periodic, respect_limits)
        outcome = _task_outcome(task, target, qp, refine, task_tol, refine_tol, refine_iterations, space)
        qp, residual_norm, met, inside = outcome.q, outcome.residual_norm, outcome.met, outcome.inside
    free = check_free(collision, qp)
    converged, verdict = final_status(met, free, verdict, inside)
    distance = run.res.distance
    out = ProjectionResult(qp, distance if distance.dtype is qb.dtype else distance.to(qb.dtype), run.accepted,
                           converged, residual_norm, verdict.field_converged, free, verdict)
    return _single(out) if single else out


def _single(r: ProjectionResult) -> ProjectionResult:
    def first(x: Tensor | None) -> Tensor | None:
        return None if x is None else x[0]

    return ProjectionResult(r.q[0], r.distance[0], r.accepted_steps[0], r.converged[0], first(r.residual_norm),
                            first(r.field_converged), first(r.free), None if r.verdict is None else r.verdict.row(0))
