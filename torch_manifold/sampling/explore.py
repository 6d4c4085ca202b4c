"""Frontier exploration of k-dimensional solution manifolds (null space of dimension ``k > 1``).

Each wave takes the frontier configurations, computes an orthonormal null-space basis
``N(q): (n, k)`` from the SVD of the Jacobian, proposes the ``2 k`` neighbours ``q +- beta N e_i``,
projects them back onto the manifold (Gauss-Newton, or zigzag corrections), and keeps the
projected neighbours that lie at least ``dedup * beta`` (periodic distance) from every stored
sample of the same start and from every earlier kept neighbour of this wave. The kept neighbours
become the next frontier. All starts (targets of a family) are explored in the same batched
waves; exploration ends when no frontier is left or ``max_samples`` is reached.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..space import JointSpace, min_distance_within_groups
from ..tasks.base import TaskMap
from ..solvers.linalg import damped_step, null_basis
from .solve import gauss_newton

Tensor = torch.Tensor


@dataclass
class FrontierTrace:
    """Raw output of :func:`explore_frontier`: samples ``q (N, n)``, ``residual_norm (N,)``,
    ``start (N,)`` long, ``budget_hit (G,)`` bool (frontier left when ``max_samples`` ran out),
    ``waves`` run."""

    q: Tensor
    residual_norm: Tensor
    start: Tensor
    budget_hit: Tensor
    waves: int


def zigzag_project(
    task: TaskMap, q: Tensor, target: Tensor, gamma: float, max_iter: int, tol: float
) -> tuple[Tensor, Tensor, Tensor]:
    """Batched zigzag correction: ``q_l = q_{l-1} + gamma d(q_{l-1})``, ``d = -J^+ r``, per row until
    ``d(q_{l-1}) . d(q_l) < 0`` or ``||r|| <= tol``. Returns ``q, ||r||, done`` (``(B, n), (B,), (B,)``)."""
    r, J = task.linearize(q, target)
    rn = torch.linalg.vector_norm(r, dim=-1)
    d = damped_step(J, r)
    done = rn <= tol
    for _ in range(max_iter):
        q_new = q + gamma * d
        r, J = task.linearize(q_new, target)
        rn_new = torch.linalg.vector_norm(r, dim=-1)
        d_new = damped_step(J, r)
        crossed = ((d * d_new).sum(-1) < 0) | (rn_new <= tol)
        upd = ~done
        q = torch.where(upd.unsqueeze(-1), q_new, q)
        d = torch.where(upd.unsqueeze(-1), d_new, d)
        rn = torch.where(upd, rn_new, rn)
        done = done | crossed
        if bool(done.all()):
            break
    return q, rn, done & torch.isfinite(rn)


def _first_of_close_pairs(x: Tensor, g: Tensor, thr2: float, space: JointSpace) -> Tensor:
    """``keep: (C,)`` bool - drop a row if an earlier row of the same group lies within ``sqrt(thr2)``."""
    C = x.shape[0]
    if C <= 1:
        return torch.ones(C, dtype=torch.bool, device=x.device)
    d2 = space.sqdist(x[:, None, :], x[None, :, :])
    earlier = torch.ones(C, C, dtype=torch.bool, device=x.device).tril(-1)
    close = (d2 < thr2) & earlier & (g[:, None] == g[None, :])
    return ~close.any(1)


def explore_frontier(
    task: TaskMap,
    q0: Tensor,
    target: Tensor,
    beta: float,
    method: str = "newton",
    tol: float = 1e-6,
    max_samples: int = 20000,
    newton_iter: int = 10,
    gamma: float = 1.05,
    zigzag_iter: int = 10,
    respect_limits: bool = False,
    dedup: float = 0.5,
    mu: float = 1e-3,
    space: JointSpace | None = None,
) -> FrontierTrace:
    """Explore the ``k = n - m`` dimensional manifolds through ``G`` starts ``q0: (G, n)``
    (targets ``(1 or G, value_dim)``) with spacing ``beta``; see the module docstring."""
    G, n = q0.shape
    k = task.n - task.m
    dev = q0.device
    space = JointSpace(task.periodic) if space is None else space
    thr2 = (dedup * beta) ** 2
    multi = target.shape[0] > 1

    r0, _ = task.linearize(q0, target)
    S = [q0]
    Srn = [torch.linalg.vector_norm(r0, dim=-1)]
    Sg = [torch.arange(G, device=dev)]
    count = G
    frontier, fg = q0, Sg[0]
    waves = 0
    while frontier.shape[0] > 0 and count < max_samples:
        waves += 1
        tf = target[fg] if multi else target
        _, J = task.linearize(frontier, tf)
        basis = null_basis(J, k)  # (F, n, k)
        dirs = torch.cat((basis, -basis), -1)  # (F, n, 2k)
        cand = (frontier.unsqueeze(-1) + beta * dirs).mT.reshape(-1, n)
        cg = fg.repeat_interleave(2 * k)
        tc = target[cg] if multi else target
        cand = space.wrap(cand)
        if method == "zigzag":
            cand, crn, ok = zigzag_project(task, cand, tc, gamma, zigzag_iter, tol)
        else:
            res = gauss_newton(task, cand, tc, tol, newton_iter, mu, max_step=beta, wrap=space.wrap)
            cand, crn, ok = res.q, res.residual_norm, res.converged
        cand = space.wrap(cand)
        if respect_limits:
            ok = ok & ((cand >= task.lower) & (cand <= task.upper)).all(-1)
        cand, crn, cg = cand[ok], crn[ok], cg[ok]
        far = min_distance_within_groups(cand, cg, torch.cat(S), torch.cat(Sg), space) ** 2 >= thr2
        cand, crn, cg = cand[far], crn[far], cg[far]
        keep = _first_of_close_pairs(cand, cg, thr2, space)
        cand, crn, cg = cand[keep], crn[keep], cg[keep]
        room = max_samples - count
        if cand.shape[0] > room:
            cand, crn, cg = cand[:room], crn[:room], cg[:room]
        S.append(cand)
        Srn.append(crn)
        Sg.append(cg)
        count += cand.shape[0]
        frontier, fg = cand, cg
    budget_hit = torch.zeros(G, dtype=torch.bool, device=dev)
    if frontier.shape[0] > 0:
        budget_hit[fg] = True
    return FrontierTrace(torch.cat(S), torch.cat(Srn), torch.cat(Sg), budget_hit, waves)
