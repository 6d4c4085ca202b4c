"""One-step and iterated projection of configurations onto the manifold encoded by a field.

Step formulas (``g = grad phi``, ``d`` the field distance, ``grad d`` its gradient):

* ``method="field"`` (the paper, Sec. IV-C): move along the direction that increases ``phi`` by the
  distance, ``q+ = q + d * g / |g|``. Exact when ``d`` is a true Euclidean distance (``|grad d| = 1``),
  e.g. for a single GP sample, where ``phi`` is one Gaussian bump and ``d`` inverts it exactly.
* ``method="gauss_newton"``: one Gauss-Newton step on the scalar equation ``d(q) = 0``, the
  minimum-norm ``dq`` with ``d + grad d . dq = 0``: ``q+ = q - d * grad d / |grad d|^2``.
  Since ``grad d = -l^2 g / (phi d)`` is parallel to ``-g``, both steps move along the same direction;
  the Gauss-Newton step divides the length by ``|grad d|``. The GP field is not a unit-gradient distance
  (summing many bumps with weights ``alpha`` rescales ``phi``, so ``|grad d| != 1`` away from the
  samples), and the Gauss-Newton length corrects that first-order mismatch: where ``d`` grows slower
  than the true distance (``|grad d| < 1``) the paper's step falls short, and vice versa. Both agree
  where the field is a true distance. ``benchmarks/bench_projection.py`` measures the two.
* ``method="mean_shift"``: Newton's step on ``log phi`` with the SE kernel's own curvature
  ``-I / l^2``: ``q+ = q + l^2 g / phi`` (for positive weights, the kernel-weighted mean of the
  samples: a mean-shift step). For the Gaussian normal profile ``phi = c exp(-s^2 / 2 l^2)`` of a
  densely sampled manifold it lands on the ridge of ``phi`` whatever the peak height ``c``, whereas
  the two distance-based steps stop on the ``phi = 1`` level set (``d`` is clamped to 0 where
  ``phi >= 1``), which is offset from the ridge when ``c != 1``. Needs ``field.lengthscale``. Its
  stopping measure is the step length ``l^2 |g| / phi`` instead of ``d``. (Derived for the Euclidean
  SE kernel; with ``ManifoldGP``'s periodic chordal kernel it is the same step near the samples.)

Where the field reports a zero ``grad d`` but a usable ``g`` (beyond ``ManifoldGP``'s distance cap), the
Gauss-Newton method falls back to the paper's step.

Rows whose step does not reduce the field distance (or, where the distance is capped and flat, does
not increase ``phi``) are left where they were (the "no progress" stop), so iterating never makes a
configuration worse by the field's own measure.

``method="auto"`` (default) picks ``"mean_shift"`` for fields with a ``lengthscale`` (``ManifoldGP``) and
``"gauss_newton"`` otherwise. In ``benchmarks/bench_projection.py`` (2000 random starts in
``[-pi, pi]^n``), mean-shift points need the least refinement on the Panda pose task (project + refine
~10x faster per solution than IK from scratch, against 2-4x for the two distance-based steps) and tie
with them on the planar arm; none of the field-only answers meets 1e-4 m (the GP's own accuracy is
~1e-3 to 1e-2), which is what the refinement is for.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from ..errors import ManifoldError
from ..field import check_field, field_batch, query_finite, select_query
from ..tasks.base import TaskMap
from ..validation import check_positive
from .refine import refine_to_task

Tensor = torch.Tensor

METHODS = ("auto", "gauss_newton", "field", "mean_shift")
_EPS = 1e-12


def _lengthscale(field: Any, method: str) -> float | None:
    if method != "mean_shift":
        return None
    l = getattr(field, "lengthscale", None)
    if l is None:
        raise ManifoldError("method='mean_shift' needs a field with a .lengthscale (the SE kernel's l)")
    return float(l)


def _mean_shift_delta(res: Any, l: float) -> tuple[Tensor, Tensor]:
    """Mean-shift displacement ``(B, n)`` (zero where phi <= 0) and the mask ``(B,)`` of rows with phi > 0."""
    phi = res.phi
    ok = phi > 0  # also False for NaN
    delta = (l * l) * res.gradient / torch.where(ok, phi, torch.ones_like(phi)).unsqueeze(-1)
    return torch.where(ok.unsqueeze(-1), delta, torch.zeros_like(delta)), ok


def _measure(res: Any, l: float | None) -> Tensor:
    """Per-row progress measure: field distance, or the mean-shift step length (inf where phi <= 0)."""
    if l is None:
        return res.distance
    delta, ok = _mean_shift_delta(res, l)
    return torch.where(ok, delta.norm(dim=-1), torch.full_like(res.phi, float("inf")))


def _step_from_query(res: Any, method: str, max_step: float | None, l: float | None = None) -> Tensor:
    """Displacement ``(B, n)`` of one projection step from a query at the current point."""
    if method == "mean_shift":
        delta = _mean_shift_delta(res, l)[0]
        if max_step is not None:
            length = delta.norm(dim=-1, keepdim=True)
            delta = delta * torch.clamp(max_step / torch.clamp(length, min=_EPS), max=1.0)
        return delta
    d = res.distance
    moving = (d > 0) & torch.isfinite(d)
    d0 = torch.where(moving, d, torch.zeros_like(d)).unsqueeze(-1)
    g = res.gradient
    norm = g.norm(dim=-1, keepdim=True)
    ok_field = moving.unsqueeze(-1) & (norm > torch.finfo(norm.dtype).tiny)
    delta = d0 * g / torch.where(ok_field, norm, torch.ones_like(norm))
    delta = torch.where(ok_field, delta, torch.zeros_like(delta))
    if method == "gauss_newton":
        # beyond the field's distance cap grad d is 0: those rows fall back to the paper's step
        gd = res.distance_gradient
        sq = (gd * gd).sum(-1, keepdim=True)
        ok = moving.unsqueeze(-1) & (sq > torch.finfo(sq.dtype).tiny)
        delta = torch.where(ok, -d0 * gd / torch.where(ok, sq, torch.ones_like(sq)), delta)
    if max_step is not None:
        length = delta.norm(dim=-1, keepdim=True)
        delta = delta * torch.clamp(max_step / torch.clamp(length, min=_EPS), max=1.0)
    return delta


def _check_method(method: str) -> str:
    if method not in METHODS:
        raise ManifoldError(f"method must be one of {METHODS}, got {method!r}")
    return method


def resolve_method(field: Any, method: str) -> str:
    """The concrete step for ``method`` on ``field`` (``"auto"`` -> mean-shift when the field has a lengthscale)."""
    _check_method(method)
    if method == "auto":
        return "mean_shift" if getattr(field, "lengthscale", None) is not None else "gauss_newton"
    return method


def projection_step(field: Any, q: Tensor, method: str = "auto", max_step: float | None = None) -> Tensor:
    """One projection step ``q: (B, n) -> (B, n)`` (or ``(n,) -> (n,)``), no safeguards.

    The raw formula of the module docstring: one field query plus a few vector operations. Rows the
    field cannot answer (zero gradient, ``phi <= 0``) and rows already on the manifold do not move.
    Differentiable when the field's query is.
    """
    if max_step is not None:
        max_step = check_positive(max_step, "max_step")
    qb, single, _ = field_batch(field, q)
    method = resolve_method(field, method)
    out = qb + _step_from_query(query_finite(field, qb), method, max_step, _lengthscale(field, method))
    return out[0] if single else out


@dataclass
class ProjectionResult:
    """Output of :func:`project`.

    Attributes:
        q: ``(B, n)`` projected configurations (refined ones when ``refine=True``).
        distance: ``(B,)`` field distance at the field-projected point (before refinement).
        steps: ``(B,)`` long, field steps accepted per row.
        converged: ``(B,)`` bool; field distance ``<= tol`` (or, for mean-shift, also a step length
            ``<= tol``), or with refinement ``residual_norm <= refine_tol``.
        residual_norm: ``(B,)`` task residual norm at ``q`` when a task was given, else ``None``.
    """

    q: Tensor
    distance: Tensor
    steps: Tensor
    converged: Tensor
    residual_norm: Tensor | None = None

    def __len__(self) -> int:
        return self.q.shape[0] if self.q.dim() == 2 else 1


def _iterate(field: Any, q: Tensor, steps: int, method: str, tol: float, max_step: float | None):
    """Safeguarded iteration; returns ``q``, field distance, steps taken and whether the measure met ``tol``."""
    l = _lengthscale(field, method)
    res = query_finite(field, q)
    m = _measure(res, l)
    done = m <= tol
    n_steps = torch.zeros(q.shape[0], dtype=torch.long, device=q.device)
    for _ in range(steps):
        if bool(done.all()):
            break
        delta = _step_from_query(res, method, max_step, l)
        q_try = q + torch.where(done.unsqueeze(-1), torch.zeros_like(delta), delta)
        res_try = query_finite(field, q_try)
        m_try = _measure(res_try, l)
        # progress: a smaller measure, or (beyond the field's distance cap, where d is flat) a larger phi
        accept = ~done & ((m_try < m) | ((m_try == m) & (res_try.phi > res.phi)))
        q = torch.where(accept.unsqueeze(-1), q_try, q)
        res = select_query(accept, res_try, res)
        m = torch.where(accept, m_try, m)
        n_steps = n_steps + accept.long()
        done = done | ~accept | (m <= tol)
    return q, res.distance, n_steps, (m <= tol) | (res.distance <= tol)


def project(
    field: Any,
    q: Tensor,
    steps: int = 1,
    task: TaskMap | None = None,
    target: Tensor | None = None,
    refine: bool = False,
    method: str = "auto",
    tol: float = 1e-6,
    max_step: float | None = None,
    refine_tol: float = 1e-10,
    refine_iterations: int = 30,
) -> ProjectionResult:
    """Project ``q: (B, n)`` (or ``(n,)``) onto the manifold encoded by ``field``.

    Up to ``steps`` projection steps (formula: see the module docstring) with a per-row stopping rule:
    a row stops when its field distance is ``<= tol`` or when a step fails to reduce it (the step is
    then not taken). With ``refine=True`` and a ``task``/``target``, the field's answer seeds the task's
    own Gauss-Newton (:func:`refine_to_task`) so that ``|f(q) - p*| <= refine_tol``.

    The field steps are differentiable (autograd through the field query); refinement is not.

    Args:
        field: a fitted field (``ManifoldGP``), see :mod:`torch_manifold.projection._field`.
        q: starting configurations.
        steps: maximum number of field steps (>= 1; 0 only with refinement).
        task, target: the task map and target defining the exact manifold (for refinement/residuals).
        refine: run the exact refinement after the field steps.
        method: ``"auto"`` (default), ``"gauss_newton"``, ``"field"`` (the paper's step) or ``"mean_shift"``.
        tol: field distance (mean-shift: step length) at which a row stops.
        max_step: optional cap on the joint-space length of one step.
        refine_tol, refine_iterations: refinement tolerance on the residual norm and iteration cap.

    Raises:
        ValueError: ``q`` of the wrong dimension or with NaN, unknown ``method``, ``refine`` without task.
        RuntimeError: a field that is not fitted.
    """
    _check_method(method)
    tol = check_positive(tol, "tol")
    if max_step is not None:
        max_step = check_positive(max_step, "max_step")
    steps = int(steps)
    if steps < 0 or (steps == 0 and not refine):
        raise ManifoldError(f"steps must be >= 1 (or 0 with refine=True), got {steps}")
    if (task is None) != (target is None):
        raise ManifoldError("task and target must be given together")
    if refine and task is None:
        raise ManifoldError("refine=True needs the task map and target (task=..., target=...)")
    qb, single, n = field_batch(field, q)
    method = resolve_method(field, method)
    if task is not None and task.n != n:
        raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
    qp, d, n_steps, converged = _iterate(field, qb, steps, method, tol, max_step)
    residual_norm = None
    if refine:
        ref = refine_to_task(task, target, qp, tol=refine_tol, max_iterations=refine_iterations)
        qp, converged, residual_norm = ref.q, ref.converged, ref.residual_norm
    elif task is not None:
        with torch.no_grad():
            residual_norm = task.residual(qp.detach(), target).norm(dim=-1)
    if single:
        return ProjectionResult(
            qp[0], d[0], n_steps[0], converged[0], None if residual_norm is None else residual_norm[0]
        )
    return ProjectionResult(qp, d, n_steps, converged, residual_norm)


class ManifoldProjection(nn.Module):
    """Projection onto a field's manifold as a layer: ``forward(q: (B, n)) -> (B, n)``.

    Holds the field (as a submodule when it is an ``nn.Module``, so ``.to()`` moves it) and the
    projection settings of :func:`project`. Without refinement the output is differentiable in ``q``
    (and in the field's parameters), so it can sit inside a torch optimiser or planner.

    Args:
        field: a fitted field.
        steps, method, tol, max_step: as in :func:`project`.
        task, target, refine: optional exact refinement (not differentiable; ``forward`` then returns
            exact solutions with gradients cut).
    """

    def __init__(
        self,
        field: Any,
        steps: int = 1,
        method: str = "auto",
        tol: float = 1e-6,
        max_step: float | None = None,
        task: TaskMap | None = None,
        target: Tensor | None = None,
        refine: bool = False,
    ) -> None:
        super().__init__()
        self.n = check_field(field)
        self.field = field
        self.steps = int(steps)
        self.method = _check_method(method)
        self.tol = check_positive(tol, "tol")
        self.max_step = max_step
        if (task is None) != (target is None):
            raise ManifoldError("task and target must be given together")
        if refine and task is None:
            raise ManifoldError("refine=True needs task=... and target=...")
        self.task = task
        self.refine = bool(refine)
        if target is not None:
            self.register_buffer("target", task.check_target(target))
        else:
            self.target = None

    def forward(self, q: Tensor) -> Tensor:
        return project(
            self.field, q, steps=self.steps, task=self.task, target=self.target, refine=self.refine,
            method=self.method, tol=self.tol, max_step=self.max_step,
        ).q

    def extra_repr(self) -> str:
        return f"n={self.n}, steps={self.steps}, method={self.method!r}, refine={self.refine}"
