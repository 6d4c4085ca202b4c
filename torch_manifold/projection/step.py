"""One projection step of configurations towards the manifold encoded by a field (the raw formulas).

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
  where the field is a true distance.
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

``method="auto"`` (default) picks ``"mean_shift"`` for fields with a ``lengthscale`` (``ManifoldGP``) and
``"gauss_newton"`` otherwise. The safeguarded iteration with its stopping rule is :func:`~.iterate.project`.
"""
from __future__ import annotations

import torch

from ..errors import ManifoldError
from ..field import Field, FieldQuery, field_batch, query_finite, working_dtype
from ..validation import check_positive
from .compat import renamed_argument

Tensor = torch.Tensor

METHODS = ("auto", "gauss_newton", "field", "mean_shift")
_EPS = 1e-12


def check_method(method: str) -> str:
    """``method`` if it is one of :data:`METHODS`, else :class:`ManifoldError`."""
    if method not in METHODS:
        raise ManifoldError(f"method must be one of {METHODS}, got {method!r}")
    return method


def resolve_method(field: Field, method: str) -> str:
    """The concrete step for ``method`` on ``field`` (``"auto"`` -> mean-shift when the field has a lengthscale)."""
    check_method(method)
    if method == "auto":
        return "mean_shift" if getattr(field, "lengthscale", None) is not None else "gauss_newton"
    return method


def method_lengthscale(field: Field, method: str) -> float | None:
    """The SE length-scale the mean-shift step needs (``None`` for the distance-based steps)."""
    if method != "mean_shift":
        return None
    l = getattr(field, "lengthscale", None)
    if l is None:
        raise ManifoldError("method='mean_shift' needs a field with a .lengthscale (the SE kernel's l)")
    return float(l)


def mean_shift_delta(res: FieldQuery, l: float) -> tuple[Tensor, Tensor]:
    """Mean-shift displacement ``(B, n)`` (zero where phi <= 0) and the mask ``(B,)`` of rows with phi > 0."""
    phi = res.phi
    ok = phi > 0  # also False for NaN
    delta = (l * l) * res.gradient / torch.where(ok, phi, torch.ones_like(phi)).unsqueeze(-1)
    return torch.where(ok.unsqueeze(-1), delta, torch.zeros_like(delta)), ok


def step_measure(res: FieldQuery, l: float | None) -> Tensor:
    """Per-row progress measure ``(B,)``: the field distance, or the mean-shift step length (inf where phi <= 0)."""
    if l is None:
        return res.distance
    delta, ok = mean_shift_delta(res, l)
    return torch.where(ok, delta.norm(dim=-1), torch.full_like(res.phi, float("inf")))


def _cap_length(delta: Tensor, max_step_length: float | None) -> Tensor:
    if max_step_length is None:
        return delta
    length = delta.norm(dim=-1, keepdim=True)
    return delta * torch.clamp(max_step_length / torch.clamp(length, min=_EPS), max=1.0)


def _distance_step(res: FieldQuery, gauss_newton: bool) -> Tensor:
    """The paper's step (or Gauss-Newton on ``d`` where ``grad d`` is usable) from a query ``(B, n)``."""
    d = res.distance
    moving = (d > 0) & torch.isfinite(d)
    d0 = torch.where(moving, d, torch.zeros_like(d)).unsqueeze(-1)
    g = res.gradient
    norm = g.norm(dim=-1, keepdim=True)
    ok_field = moving.unsqueeze(-1) & (norm > torch.finfo(norm.dtype).tiny)
    delta = d0 * g / torch.where(ok_field, norm, torch.ones_like(norm))
    delta = torch.where(ok_field, delta, torch.zeros_like(delta))
    if gauss_newton:
        # beyond the field's distance cap grad d is 0: those rows fall back to the paper's step
        gd = res.distance_gradient
        sq = (gd * gd).sum(-1, keepdim=True)
        ok = moving.unsqueeze(-1) & (sq > torch.finfo(sq.dtype).tiny)
        delta = torch.where(ok, -d0 * gd / torch.where(ok, sq, torch.ones_like(sq)), delta)
    return delta


def step_from_query(res: FieldQuery, method: str, max_step_length: float | None, l: float | None = None) -> Tensor:
    """Displacement ``(B, n)`` of one projection step from a query ``res`` at the current point."""
    if method == "mean_shift":
        if l is None:
            raise ManifoldError("the mean-shift step needs the field's lengthscale")
        return _cap_length(mean_shift_delta(res, l)[0], max_step_length)
    return _cap_length(_distance_step(res, method == "gauss_newton"), max_step_length)


def projection_step(
    field: Field,
    q: Tensor,
    method: str = "auto",
    max_step_length: float | None = None,
    *,
    max_step: float | None = None,
) -> Tensor:
    """One projection step ``q: (B, n) -> (B, n)`` (or ``(n,) -> (n,)``), no safeguards.

    The raw formula of the module docstring: one field query plus a few vector operations. Rows the
    field cannot answer (zero gradient, ``phi <= 0``) and rows already on the manifold do not move.
    Differentiable when the field's query is. float16/bfloat16 ``q`` are computed in float32 and returned
    in their own dtype; integer ``q`` in the field's dtype; an empty batch gives an empty result.

    Args:
        max_step_length: optional cap on the joint-space length of the step (``max_step=`` is its
            deprecated name).
    """
    max_step_length = renamed_argument(max_step, max_step_length, None, "max_step", "max_step_length",
                                       "projection_step")
    if max_step_length is not None:
        max_step_length = check_positive(max_step_length, "max_step_length")
    qb, single, _ = field_batch(field, q)
    method = resolve_method(field, method)
    x = qb.to(working_dtype(qb.dtype))
    out = x + step_from_query(query_finite(field, x), method, max_step_length, method_lengthscale(field, method))
    out = out.to(qb.dtype)
    return out[0] if single else out
