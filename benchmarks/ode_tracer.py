"""Peer baseline: an ODE null-space tracer, written from the description of trace-based methods.

The self-motion manifold of a task with one redundant degree of freedom is the integral curve of
the unit null vector field ``v(q)`` of ``J(q)``. A trace-based method integrates
``dq/ds = v(q)`` with a fixed-step explicit Runge-Kutta scheme, keeping the sign of ``v``
continuous along the curve, and stops when the trace returns near its start. There is no
projection back onto ``f(q) = p*``: integration error accumulates as task residual, which is what
this peer is here to show against the projected traversal of :func:`torch_manifold.sample_manifold`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from torch_manifold.tasks.base import TaskMap

Tensor = torch.Tensor


def unit_null_vector(task: TaskMap, q: Tensor, target: Tensor, reference: Tensor | None = None) -> Tensor:
    """Unit vector spanning ``Null(J(q))`` for ``q: (B, n)`` with one redundant DOF -> ``(B, n)``.

    The sign is chosen so that ``v . reference > 0`` when a reference direction is given.
    """
    _, J = task.linearize(q, target)
    v = torch.linalg.svd(J, full_matrices=True).Vh[..., -1, :]
    if reference is not None:
        v = torch.where((v * reference).sum(-1, keepdim=True) < 0, -v, v)
    return v


@dataclass
class OdeTrace:
    """Result of :func:`trace_null_space_ode`: ``q: (T, n)`` points, ``residual_norm: (T,)``."""

    q: Tensor
    residual_norm: Tensor
    closed: bool
    elapsed: float
    step: float


def trace_null_space_ode(
    task: TaskMap, target: Tensor, q0: Tensor, step: float = 0.05, order: int = 4, max_steps: int = 20000,
    periodic: bool | None = None,
) -> OdeTrace:
    """Integrate the unit null vector field from ``q0: (n,)`` at fixed ``step``.

    ``order`` picks the explicit Runge-Kutta scheme: 1 (Euler), 2 (midpoint) or 4 (classical RK4).

    Closure: once the trace has moved more than ``4 * step`` away from its start, it stops when it
    comes back within ``step`` of the start (periodic joint distance). ``max_steps`` bounds the run.
    ``periodic=True`` treats every joint as an angle in ``[-pi, pi]`` (the paper's configuration
    space) even where the task marks it limited; ``None`` uses ``task.periodic``.
    """
    if order not in (1, 2, 4):
        raise ValueError(f"order must be 1, 2 or 4, got {order}")
    if not step > 0:
        raise ValueError(f"step must be positive, got {step}")
    t = task.check_target(target, 1)
    q = q0.reshape(1, -1).to(task.dtype)
    start = q.clone()
    mask = task.periodic if periodic is None else torch.full_like(task.periodic, bool(periodic))

    def wrap(x: Tensor) -> Tensor:
        return torch.where(mask, torch.remainder(x + math.pi, 2 * math.pi) - math.pi, x)

    v_prev = unit_null_vector(task, q, t)
    points, left_start, closed = [q], False, False
    t0 = time.perf_counter()
    for _ in range(max_steps):
        k1 = unit_null_vector(task, q, t, v_prev)
        if order == 1:
            q, v_prev = q + step * k1, k1
        elif order == 2:
            k2 = unit_null_vector(task, q + 0.5 * step * k1, t, k1)
            q, v_prev = q + step * k2, k2
        else:
            k2 = unit_null_vector(task, q + 0.5 * step * k1, t, k1)
            k3 = unit_null_vector(task, q + 0.5 * step * k2, t, k2)
            k4 = unit_null_vector(task, q + step * k3, t, k3)
            q, v_prev = q + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), k4
        points.append(q)
        gap = wrap(q - start).norm()
        if gap > 4 * step:
            left_start = True
        elif left_start and gap < step:
            closed = True
            break
    elapsed = time.perf_counter() - t0
    trace = torch.cat(points)
    res = task._residual(trace, t).norm(dim=-1)
    return OdeTrace(wrap(trace), res, closed, elapsed, step)


__all__ = ["trace_null_space_ode", "unit_null_vector", "OdeTrace"]
