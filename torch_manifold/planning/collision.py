"""What the planners need from a collision checker, and the dense check of straight joint-space segments.

The protocol is a callable ``q: (B, n) -> (B,)``:

* float output: signed distance in metres (negative = penetration), e.g. a
  :class:`~torch_manifold.collision.CollisionModel`; ``q`` is free when the distance is ``> margin``.
  :func:`plan_to_manifold` also needs it differentiable (a ``CollisionModel`` gives its smooth min through
  ``forward(q, smooth=t)``, any other callable is used as it is);
* bool output: ``True`` = free (no clearance is reported, and the optimisation planner cannot use it).

:class:`Clearance` wraps either kind once, with the margin, so the planners ask ``free(q)`` and ``distance(q)``.
"""
from __future__ import annotations

import math
from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..sampling.free_arcs import check_collision, refuse_nan_distances
from ..space import JointSpace

Tensor = torch.Tensor


class Clearance:
    """A collision checker (module docstring) with its margin; ``None`` means nothing to collide with.

    Args:
        collision: ``None``, a ``CollisionModel`` or a callable ``q (B, n) -> (B,)`` (signed distances or bools).
        margin: a configuration is free when its signed distance is ``> margin`` (metres).
    """

    def __init__(self, collision: Any, margin: float = 0.0) -> None:
        if collision is not None and not callable(collision):
            raise ManifoldTypeError(
                f"collision must be None, a CollisionModel or a callable q -> (B,), got {type(collision).__name__}")
        margin = float(margin)
        if not math.isfinite(margin):
            raise ManifoldError(f"collision_margin must be a finite number of metres, got {margin!r}")
        self.fn = collision
        self.margin = margin
        self._has_distance: bool | None = None

    @property
    def active(self) -> bool:
        return self.fn is not None

    def check(self, q: Tensor) -> tuple[Tensor, Tensor | None]:
        """``free (B,)`` bool and ``distance (B,)`` (``None`` for a bool checker) of ``q: (B, n)``, no autograd."""
        if self.fn is None:
            return torch.ones(q.shape[0], dtype=torch.bool, device=q.device), None
        if q.shape[0] == 0:
            return torch.ones(0, dtype=torch.bool, device=q.device), q.new_zeros(0)
        free, dist = check_collision(self.fn, q, self.margin)  # a NaN distance is refused there
        self._has_distance = dist is not None
        return free.to(q.device), None if dist is None else dist.to(device=q.device, dtype=q.dtype)

    def free(self, q: Tensor) -> Tensor:
        """``(B,)`` bool: ``q: (B, n)`` is free (everything is free without a checker)."""
        return self.check(q)[0]

    def min_distance(self, dist: Tensor | None) -> float:
        """The plan's ``min_clearance`` from the distances of a check (``inf`` without a checker)."""
        if self.fn is None:
            return math.inf
        if dist is None:
            return math.nan
        return float(dist.min()) if dist.numel() else math.inf

    def motion_bound(self, dq: Tensor) -> Tensor | None:
        """``(B,)`` the most the signed distance can change along the straight segments ``q -> q + dq`` (``dq: (B,
        n)``): a ``CollisionModel``'s :meth:`~torch_manifold.collision.CollisionModel.motion_bound`; None for other
        checkers (nothing is known about how they vary)."""
        bound = getattr(self.fn, "motion_bound", None)
        return bound(dq) if callable(bound) else None

    def smooth_distance(self, q: Tensor, temperature: float | None) -> Tensor:
        """Differentiable signed distance ``(B,)`` of ``q: (B, n)`` (a CollisionModel's smooth min when it has one)."""
        if self.fn is None:
            raise ManifoldError("no collision checker to differentiate")
        fn = self.fn
        if temperature is not None and hasattr(fn, "is_free") and hasattr(fn, "distances"):
            out = fn(q, smooth=temperature)
        else:
            out = fn(q)
        if not isinstance(out, torch.Tensor) or out.shape != (q.shape[0],) or not out.is_floating_point():
            raise ManifoldTypeError(
                "the optimisation planner needs collision(q) to return (B,) signed distances (floats), got "
                f"{type(out).__name__} {getattr(out, 'dtype', '')} {tuple(getattr(out, 'shape', ()))}")
        refuse_nan_distances(out.detach(), q.detach())
        return out.to(q.dtype)


    def smooth_distance_and_gradient(self, q: Tensor, temperature: float | None) -> tuple[Tensor, Tensor]:
        """:meth:`smooth_distance` ``(B,)`` and its gradient ``(B, n)`` at ``q: (B, n)``: a CollisionModel's own
        :meth:`~torch_manifold.collision.CollisionModel.smooth_distance_and_gradient` (compiled with numba), else
        one autograd pass."""
        fn = self.fn
        if temperature is not None and callable(getattr(fn, "smooth_distance_and_gradient", None)):
            c, grad = fn.smooth_distance_and_gradient(q, temperature)
            return c.to(q.dtype), grad.to(q.dtype)
        x = q.detach().requires_grad_(True)
        with torch.enable_grad():
            c = self.smooth_distance(x, temperature)
            (grad,) = torch.autograd.grad(c.sum(), x)
        return c.detach(), grad


def segment_points(a: Tensor, b: Tensor, pieces: Tensor, space: JointSpace) -> tuple[Tensor, Tensor]:
    """Interior points of the straight segments ``a[i] -> b[i]`` (``a, b: (S, n)``), ``pieces[i]`` equal parts each.

    Returns ``points (P, n)`` (wrapped where joints are periodic) and ``owner (P,)``: the segment of each point.
    Segments with ``pieces <= 1`` contribute nothing.
    """
    pieces = pieces.clamp_min(1)
    inner = pieces - 1
    owner = torch.repeat_interleave(torch.arange(a.shape[0], device=a.device), inner)
    if owner.numel() == 0:
        return a.new_zeros(0, a.shape[1]), owner
    first = torch.cumsum(inner, 0) - inner  # index of each segment's first interior point
    k = torch.arange(owner.numel(), device=a.device) - first[owner] + 1
    frac = (k.to(a.dtype) / pieces[owner].to(a.dtype)).unsqueeze(-1)
    step = space.wrap(b - a)
    return space.wrap(a[owner] + frac * step[owner]), owner


def check_segments(path: Tensor, clearance: Clearance, space: JointSpace, resolution: float,
                   ends: Tensor | None = None) -> tuple[Tensor, float]:
    """Dense collision check of the straight segments of ``path: (T, n)`` at joint-space ``resolution``.

    With ``ends``, the signed distances ``(T,)`` at the waypoints, and a checker that bounds its own change
    (:meth:`Clearance.motion_bound`), a segment whose certified clearance ``(d_a + d_b - bound) / 2`` exceeds the
    margin is free everywhere along it (:mod:`torch_manifold.collision.motion`) and is not sampled.

    Returns ``bad (T - 1,)`` bool (the segment, or one of its interior points, is in collision) and the
    smallest distance over the sampled interior points (``inf``/``nan`` as :meth:`Clearance.min_distance`).
    The waypoints themselves are not checked here.
    """
    T = path.shape[0]
    bad = torch.zeros(max(T - 1, 0), dtype=torch.bool, device=path.device)
    if T < 2 or not clearance.active:
        return bad, clearance.min_distance(None) if clearance.active else math.inf
    a, b = path[:-1], path[1:]
    step = space.wrap(b - a)
    pieces = torch.ceil(torch.linalg.vector_norm(step, dim=-1) / resolution).long()
    bound = None if ends is None else clearance.motion_bound(step)
    if ends is not None and bound is not None:
        certified = (ends[:-1] + ends[1:] - bound.to(ends)) > 2 * clearance.margin
        pieces = torch.where(certified, 0, pieces)
    pts, owner = segment_points(a, b, pieces, space)
    free, dist = clearance.check(pts)
    if pts.shape[0]:
        bad[owner[~free]] = True
    return bad, clearance.min_distance(dist) if pts.shape[0] else math.inf
