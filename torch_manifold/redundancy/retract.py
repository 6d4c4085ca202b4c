"""Back onto the manifold after an ascent step, with the shared solver; a step that reaches a joint limit lands on it.

A trial ``q + L d`` that would leave the enforced limits is shortened to the first limit it meets and the joint that
meets it is held there while the others solve ``f(q) = p*`` (its Jacobian column removed: the mechanism of
:class:`~torch_manifold.solvers.LimitAware`, held from the start), so an optimum on a limit is reached in one step
instead of creeping up to it. Other rows go through :func:`~torch_manifold.projection.refine_to_task`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from ..projection import refine_to_task
from ..solvers import DampedStep, solve
from ..space import JointSpace

Tensor = torch.Tensor


class HeldColumns:
    """``linearize`` of ``task`` with the columns of ``held (B, n)`` joints zeroed: those joints never move."""

    def __init__(self, task: Any, held: Tensor) -> None:
        self.task, self.held = task, held

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        r, J = self.task.linearize(q, target)
        return r, torch.where(self.held[:, None, :], 0.0, J)


@dataclass
class Retracted:
    """``q (B, n)`` on the manifold where ``converged (B,)``, with ``residual_norm (B,)``."""

    q: Tensor
    residual_norm: Tensor
    converged: Tensor


def limit_step(q: Tensor, direction: Tensor, length: Tensor, space: JointSpace) -> tuple[Tensor, Tensor]:
    """``(length (B,), held (B, n))``: the step length cut at the first enforced limit along ``direction`` and the
    joint that meets it (none where the step stays inside)."""
    held = torch.zeros_like(q, dtype=torch.bool)
    if not space.enforces_limits:
        return length, held
    room = torch.where(direction > 0, (space.upper - q) / direction,
                       torch.where(direction < 0, (space.lower - q) / direction, torch.inf))
    room = torch.nan_to_num(room, nan=torch.inf, posinf=torch.inf).clamp_min(0.0)
    first, joint = room.min(-1)
    cut = first < length
    held[cut, joint[cut]] = True
    return torch.where(cut, first, length), held


def retract(task, tgt: Tensor, q: Tensor, direction: Tensor, length: Tensor, space: JointSpace, tol: float,
            iterations: int, periodic, respect_limits) -> Retracted:
    """The trial rows ``q + length direction`` back on ``f(q) = tgt`` (module docstring)."""
    step, held = limit_step(q, direction, length, space)
    trial = q + step[:, None] * direction
    hits = held.any(-1)
    if space.enforces_limits:
        trial = torch.where(held & (direction > 0), space.upper, torch.where(held, space.lower, trial))
    ref = refine_to_task(task, tgt, trial, tol=tol, max_iterations=iterations, periodic=periodic,
                         respect_limits=respect_limits)
    out = Retracted(ref.q, ref.residual_norm, ref.converged)
    if bool(hits.any()):
        rows = hits.nonzero()[:, 0]
        x = space.constrain(trial[rows])
        res = solve(HeldColumns(task, held[rows]), x, tgt[rows], tol, iterations,
                    DampedStep(damping=1.0, damping_floor=1e-12), rule="halving", wrap=space.constrain)
        out.q[rows], out.residual_norm[rows] = res.q, res.residual_norm
        out.converged[rows] = res.converged & space.inside(res.q)
    return out
