"""Frontier exploration of k-dimensional solution manifolds (null space of dimension ``k > 1``).

Each wave takes the frontier configurations, computes an orthonormal null-space basis ``N(q): (n, k)``
from the SVD of the Jacobian, proposes the ``2 k`` neighbours ``q +- beta N e_i``, projects them back onto
the manifold with the shared solver (Gauss-Newton, or zigzag corrections), and keeps the projected
neighbours that lie at least ``dedup * beta`` (periodic distance) from every stored sample of the same
start and from every earlier kept neighbour of this wave. The kept neighbours become the next frontier.
All starts (targets of a family) are explored in the same batched waves; exploration ends when no
frontier is left or ``max_samples`` is reached. De-duplication goes through
:class:`~torch_manifold.sampling.neighbours.SortedSamples`, so memory stays ``O(N n)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from ..solvers import DampedStep, solve
from ..solvers.linalg import null_basis
from ..space import JointSpace
from .neighbours import SortedSamples, first_of_close_pairs
from .tracer import TraceOptions

Tensor = torch.Tensor


@dataclass
class FrontierTrace:
    """Raw output of :func:`explore_frontier`: samples ``q (N, n)``, ``residual_norm (N,)``, ``start (N,)``
    group index, ``budget_hit (G,)`` (frontier left when ``max_samples`` ran out), ``waves`` run and the
    ``conditioning (G,)`` ``sigma_min / sigma_max`` of the Jacobian at each start."""

    q: Tensor
    residual_norm: Tensor
    start: Tensor
    budget_hit: Tensor
    waves: int
    conditioning: Tensor


def _project(task, cand: Tensor, target: Tensor, opts: TraceOptions,
             space: JointSpace) -> tuple[Tensor, Tensor, Tensor]:
    """Candidates ``(C, n)`` back onto the manifold: ``q``, ``||r||`` and whether each was accepted."""
    if opts.method == "zigzag":
        step, rule, iters = DampedStep(damping=opts.damping, gain=opts.gamma), "crossing", opts.zigzag_iter
    else:
        step, rule, iters = DampedStep(damping=opts.damping, max_step=opts.step), "freeze", opts.newton_iter
    res = solve(task, cand, target, opts.tol, iters, step, rule, wrap=space.wrap)
    ok = res.finished
    if opts.respect_limits:
        ok = ok & space.inside(res.q)
    return res.q, res.residual_norm, ok


def _neighbours(task, frontier: Tensor, fg: Tensor, targets: Tensor, beta: float, space: JointSpace):
    """The ``2 k`` tangent neighbours of every frontier row ``(F 2k, n)`` and their groups."""
    k = task.n - task.m
    tf = targets[fg] if targets.shape[0] > 1 else targets
    _, J = task.linearize(frontier, tf)
    basis = null_basis(J, k)  # (F, n, k)
    dirs = torch.cat((basis, -basis), -1)  # (F, n, 2k)
    cand = (frontier.unsqueeze(-1) + beta * dirs).mT.reshape(-1, task.n)
    return space.wrap(cand), fg.repeat_interleave(2 * k)


def explore_frontier(task, q0: Tensor, targets: Tensor, opts: TraceOptions, max_samples: int = 20000,
                     dedup: float = 0.7, space: JointSpace | None = None,
                     progress: Callable[[int], None] | None = None) -> FrontierTrace:
    """Explore the ``k = n - m`` dimensional manifolds through ``G`` starts ``q0: (G, n)`` (targets
    ``(1 or G, value_dim)``) with spacing ``opts.step``; see the module docstring. ``progress(count)`` is
    called after every wave."""
    G = q0.shape[0]
    space = JointSpace(task.periodic) if space is None else space
    radius = dedup * opts.step
    r0, J0 = task.linearize(q0, targets)
    sv = torch.linalg.svdvals(J0)
    conditioning = sv[:, -1] / (sv[:, 0] + 1e-300)
    groups = torch.arange(G, device=q0.device)
    qs, rns, gs = [q0], [torch.linalg.vector_norm(r0, dim=-1)], [groups]
    stored = SortedSamples(space, radius)
    stored.add(q0, groups)
    count, waves = G, 0
    frontier, fg = q0, groups
    while frontier.shape[0] > 0 and count < max_samples:
        waves += 1
        cand, cg = _neighbours(task, frontier, fg, targets, opts.step, space)
        cand, crn, ok = _project(task, cand, targets[cg] if targets.shape[0] > 1 else targets, opts, space)
        cand, crn, cg = cand[ok], crn[ok], cg[ok]
        fresh = ~stored.any_within(cand, cg)
        cand, crn, cg = cand[fresh], crn[fresh], cg[fresh]
        keep = first_of_close_pairs(cand, cg, radius, space)
        room = max_samples - count
        cand, crn, cg = cand[keep][:room], crn[keep][:room], cg[keep][:room]
        stored.add(cand, cg)
        qs.append(cand)
        rns.append(crn)
        gs.append(cg)
        count += cand.shape[0]
        frontier, fg = cand, cg
        if progress is not None:
            progress(count)
    budget_hit = torch.zeros(G, dtype=torch.bool, device=q0.device)
    if frontier.shape[0] > 0:
        budget_hit[fg] = True
    return FrontierTrace(torch.cat(qs), torch.cat(rns), torch.cat(gs), budget_hit, waves, conditioning)
