"""Checks and steps shared by the planners: arguments, bringing a configuration onto its manifold, final checks."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..field import check_device
from ..space import JointSpace
from ..tasks.base import TaskMap
from ..validation import as_batch, check_positive
from .collision import Clearance, check_segments
from .densify import project_rows, residual_norms

Tensor = torch.Tensor


def check_task(task: Any) -> TaskMap:
    """``task`` as a redundant :class:`~torch_manifold.TaskMap` (``n > m``)."""
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    if task.n <= task.m:
        raise ManifoldError(f"task has no redundancy (n={task.n}, m={task.m}): there is no manifold to move in")
    return task


def check_configuration(task: TaskMap, q: Any, name: str, space: JointSpace) -> Tensor:
    """One configuration ``(n,)`` in the task's dtype, finite, on its device and inside the enforced limits."""
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"{name} must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() != 1:
        raise ManifoldError(f"{name} must be one configuration of shape ({task.n},), got {tuple(q.shape)}")
    check_device(q, task.device, name, "the task")
    q, _ = as_batch(q, task.n, name)
    q = q.detach().to(task.dtype)
    if not bool(space.inside(q).all()):
        lo, hi = space.lower, space.upper
        j = int(((q < lo) | (q > hi)).nonzero()[0, 1])
        raise ManifoldError(f"{name} is outside the joint limits: joint {j} = {float(q[0, j]):.4g} not in "
                            f"[{float(lo[j]):.4g}, {float(hi[j]):.4g}]")
    return q[0]


def check_options(**values: float) -> dict[str, float]:
    """Each keyword as a finite positive float (named in the error)."""
    return {name: check_positive(v, name) for name, v in values.items()}


def check_weights(**values: Any) -> dict[str, float]:
    """Each keyword as a finite float ``>= 0`` (a cost weight: zero switches its term off), named in the error."""
    out = {}
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ManifoldError(f"{name} must be a finite number >= 0, got {v!r}")
        out[name] = float(v)
    return out


def check_count(value: Any, name: str, minimum: int = 0) -> int:
    """``value`` as an int ``>= minimum`` (a bool, a float with a fraction or a smaller value is refused, named)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value) or int(value) < minimum:
        raise ManifoldError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_move_limit(value: float | None, name: str) -> float:
    """``value`` as a positive finite float, ``None`` as ``inf`` (any move allowed)."""
    return math.inf if value is None else check_positive(value, name)


@dataclass
class Endpoint:
    """A configuration brought onto its manifold: ``q (n,)``, ``residual_norm``, ``moved`` (rad), ``ok``."""

    q: Tensor
    residual_norm: float
    moved: float
    ok: bool


def onto_manifold(task: TaskMap, target: Tensor, q: Tensor, tol: float, space: JointSpace) -> Endpoint:
    """``q: (n,)`` projected onto ``f(q) = target`` (checked ``(1, value_dim)``) unless it is already within ``tol``."""
    rn0 = float(residual_norms(task, q[None], target)[0])
    if rn0 <= tol:
        return Endpoint(q, rn0, 0.0, True)
    with torch.no_grad():
        p, rn, ok = project_rows(task, q[None], target, tol, space, max_iter=50)
    moved = float(torch.linalg.vector_norm(space.wrap(p[0] - q)))
    return Endpoint(p[0], float(rn[0]), moved, bool(ok[0]))


def endpoint_problem(name: str, end: Endpoint, tol: float) -> str | None:
    """The failure sentence for an endpoint that could not be brought onto the manifold (``None`` if it was)."""
    if end.ok:
        return None
    return (f"{name} could not be brought onto the manifold: Newton projection stopped at residual "
            f"{end.residual_norm:.3g} (tol {tol:g}); is the target reachable from there?")


def moved_problem(name: str, end: Endpoint, limit: float, knob: str) -> str | None:
    """The failure sentence for an endpoint the projection moved farther than ``limit`` rad (``None`` if it did not):
    the configuration given is not on the manifold, and a plan to or from the projected one would not start or end
    where it was asked to."""
    if end.moved <= limit:
        return None
    return (f"{name} is off the manifold: bringing it onto f(q) = target moved it {end.moved:.3g} rad, more than "
            f"{knob}={limit:g}; pass a configuration on the manifold, or a larger {knob} (None: any move) to "
            "plan from the projected one")


def collision_problem(names: list[str], q: Tensor, clearance: Clearance) -> str | None:
    """The failure sentence when one of the configurations ``q: (k, n)`` (named) is in collision."""
    free, dist = clearance.check(q)
    for k, name in enumerate(names):
        if not bool(free[k]):
            d = "" if dist is None else f" (signed distance {float(dist[k]):+.4f} m, margin {clearance.margin:g} m)"
            return f"{name} is in collision{d}"
    return None


@dataclass
class PathCheck:
    """The planner's own final check of a path: bad waypoints / segments, limits and the smallest clearance."""

    bad_waypoints: Tensor
    bad_segments: Tensor
    outside_limits: Tensor
    min_clearance: float


def check_path(path: Tensor, clearance: Clearance, space: JointSpace, resolution: float) -> PathCheck:
    """Waypoints ``path: (T, n)`` free and inside the enforced limits; straight segments free at ``resolution``
    (or certified free by the checker's motion bound, see :func:`.collision.check_segments`)."""
    free, dist = clearance.check(path)
    seg_bad, seg_min = check_segments(path, clearance, space, resolution, ends=dist)
    outside = ~space.inside(path)
    lo = clearance.min_distance(dist)
    min_c = min(lo, seg_min) if not (math.isnan(lo) or math.isnan(seg_min)) else math.nan
    return PathCheck(~free, seg_bad, outside, min_c)
