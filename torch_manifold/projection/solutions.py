"""Configurations spread over the manifold, drawn from the field alone ("get poses from the manifold")."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from ..arrays import plain_float64
from ..errors import ManifoldError
from ..field import Field, check_field
from ..tasks.base import TaskMap
from ..validation import check_positive
from .compat import renamed_argument
from .iterate import project
from .refine import refine_to_task
from .status import CollisionTest, check_free

Tensor = torch.Tensor


@dataclass
class ManifoldSolutions:
    """Output of :func:`manifold_solutions`.

    Attributes:
        q: ``(K, n)`` configurations, spread by farthest-point selection.
        distance: ``(K,)`` field distance of the field-projected points.
        residual_norm: ``(K,)`` task residual norm when a task was given, else ``None``.
        n_candidates: how many random starts were projected.
        n_valid: how many of them reached the manifold (and, with a collision test, were free) before spreading.
        n_in_collision: how many otherwise valid candidates the collision test rejected (0 without one).
    """

    q: Tensor
    distance: Tensor
    residual_norm: Tensor | None
    n_candidates: int
    n_valid: int
    n_in_collision: int = 0

    def __len__(self) -> int:
        return self.q.shape[0]


#: relative gap below which two squared distances count as equal in :func:`farthest_point_indices`
TIE = 1e-12


def farthest_point_indices(points: Tensor, k: int, first: int = 0) -> Tensor:
    """Indices ``(k,)`` of a greedy farthest-point subset of ``points: (N, n)`` (Euclidean).

    Starts at ``first``; each next index maximises the distance to the chosen set; distances equal to within
    rounding (relative :data:`TIE`) count as ties and go to the lowest index, so the picks do not depend on how a
    backend orders its sums (symmetric configurations give exact ties). ``k`` is capped at ``N``. The loop is
    sequential (each pick depends on the previous ones), so plain CPU float64 points run it on numpy
    (:func:`farthest_rows`, about 2.5x faster than :func:`farthest_rows_torch` at 200 points; the same picks).
    """
    if points.dim() != 2:
        raise ManifoldError(f"points must have shape (N, n), got {tuple(points.shape)}")
    N = points.shape[0]
    k, first = min(int(k), N), int(first)
    if k < 1:
        raise ManifoldError("need k >= 1 and at least one point")
    if not 0 <= first < N:
        raise ManifoldError(f"first must index one of the {N} points, got {first}")
    pts = points.detach()
    if plain_float64(pts):  # a CPU tensor: the indices come back on the CPU
        return torch.from_numpy(farthest_rows(pts.numpy(), k, first))
    return farthest_rows_torch(pts, k, first)


def farthest_rows(points: np.ndarray, k: int, first: int) -> np.ndarray:
    """The numpy kernel of :func:`farthest_point_indices`: ``(k,)`` int64 indices, ``1 <= k <= N``."""
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = first
    nearest = np.square(points - points[first]).sum(-1)
    for i in range(1, k):
        idx = int(np.argmax(nearest >= nearest.max() * (1.0 - TIE)))
        chosen[i] = idx
        np.minimum(nearest, np.square(points - points[idx]).sum(-1), out=nearest)
    return chosen


def farthest_rows_torch(points: Tensor, k: int, first: int) -> Tensor:
    """The torch twin of :func:`farthest_rows` (any device and dtype): ``(k,)`` long indices."""
    chosen = torch.empty(k, dtype=torch.long, device=points.device)
    chosen[0] = first
    nearest = (points - points[first]).square().sum(-1)
    for i in range(1, k):
        idx = torch.argmax((nearest >= nearest.max() * (1.0 - TIE)).to(torch.int8))
        chosen[i] = idx
        nearest = torch.minimum(nearest, (points - points[idx]).square().sum(-1))
    return chosen


def _bounds(n: int, task: TaskMap | None, lower: Tensor | None, upper: Tensor | None, dtype: torch.dtype,
            device: torch.device | str) -> tuple[Tensor, Tensor]:
    """Sampling box ``(n,), (n,)``: the given bounds, else the task's joint limits, else ``[-pi, pi]^n``."""
    if lower is None:
        lower = task.lower if task is not None else torch.full((n,), -math.pi)
    if upper is None:
        upper = task.upper if task is not None else torch.full((n,), math.pi)
    lo = torch.as_tensor(lower, dtype=dtype, device=device).expand(n)
    hi = torch.as_tensor(upper, dtype=dtype, device=device).expand(n)
    if bool((lo >= hi).any()):
        raise ManifoldError("lower must be < upper in every joint")
    return lo, hi


def _candidates(field: Field, starts: Tensor, max_steps: int, tol: float, task: TaskMap | None,
                target: Tensor | None, refine_tol: float) -> tuple[Tensor, Tensor, Tensor | None]:
    """Projected (and refined) candidates that reached the manifold: ``q (K, n)``, ``distance (K,)``, residuals."""
    res = project(field, starts, max_steps=max_steps, tol=min(tol, 1e-6))
    keep = res.distance <= tol
    q, dist = res.q[keep], res.distance[keep]
    residual_norm = None
    if task is not None and target is not None:
        ref = refine_to_task(task, target, q, tol=refine_tol)
        q, dist, residual_norm = ref.q[ref.converged], dist[ref.converged], ref.residual_norm[ref.converged]
    return q, dist, residual_norm


def manifold_solutions(
    field: Field,
    n_solutions: int,
    task: TaskMap | None = None,
    target: Tensor | None = None,
    n_candidates: int | None = None,
    lower: Tensor | None = None,
    upper: Tensor | None = None,
    max_steps: int = 3,
    tol: float = 1e-3,
    refine_tol: float = 1e-10,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
    collision: CollisionTest | None = None,
    *,
    steps: int | None = None,
) -> ManifoldSolutions:
    """Draw up to ``n_solutions`` configurations spread over the field's manifold.

    Uniform random starts in ``[lower, upper]`` (the task's joint limits, else ``[-pi, pi]^n``) are
    projected with :func:`project` (up to ``max_steps`` field steps; ``steps=`` is its deprecated name); those
    whose field distance is ``<= tol`` are kept, refined to exact solutions (``|f(q) - p*| <= refine_tol``,
    failures dropped) when ``task``/``target`` are given, filtered by ``collision`` (a test
    ``q: (B, n) -> (B,)`` bool, ``True`` = free; the count rejected is ``n_in_collision``), and a
    farthest-point subset of ``n_solutions`` is returned. Fewer are returned if fewer candidates qualify;
    none raises ``RuntimeError``.
    """
    max_steps = renamed_argument(steps, max_steps, 3, "steps", "max_steps", "manifold_solutions")
    n = check_field(field)
    n_solutions = int(n_solutions)
    if n_solutions < 1:
        raise ManifoldError(f"n_solutions must be >= 1, got {n_solutions}")
    n_candidates = 8 * n_solutions if n_candidates is None else int(n_candidates)
    if n_candidates < n_solutions:
        raise ManifoldError(f"n_candidates ({n_candidates}) must be >= n_solutions ({n_solutions})")
    tol = check_positive(tol, "tol")
    if (task is None) != (target is None):
        raise ManifoldError("task and target must be given together")
    if task is not None and task.n != n:
        raise ManifoldError(f"task has n={task.n} joints but the field is defined on dimension {n}")
    if device is None:
        device = task.device if task is not None else "cpu"
    lower, upper = _bounds(n, task, lower, upper, dtype, device)
    u = torch.rand(n_candidates, n, generator=generator, dtype=dtype, device="cpu").to(device)
    with torch.no_grad():
        q, dist, residual_norm = _candidates(field, lower + (upper - lower) * u, max_steps, tol, task, target,
                                             refine_tol)
        free = check_free(collision, q)
    n_in_collision = 0
    if free is not None:
        n_in_collision = int((~free).sum())
        q, dist = q[free], dist[free]
        residual_norm = None if residual_norm is None else residual_norm[free]
    if q.shape[0] == 0:
        why = f" ({n_in_collision} reached it but were in collision)" if n_in_collision else ""
        raise RuntimeError(
            f"none of {n_candidates} random starts reached the manifold within tol={tol}{why}; "
            "raise n_candidates or max_steps, or check that the field was fitted on this task's samples"
        )
    idx = farthest_point_indices(q, n_solutions)
    return ManifoldSolutions(q[idx], dist[idx], None if residual_norm is None else residual_norm[idx],
                             n_candidates, q.shape[0], n_in_collision)
