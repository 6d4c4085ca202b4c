"""The manifolds of a chunk's poses, searched and traced in batches over the chunk with per-pose seeds.

:func:`chunk_manifolds` does for every pose of a chunk what :func:`~torch_manifold.sample_manifold` with
``max_components > 1`` does for one target, but batched over the chunk (a few solver and traversal calls per chunk
instead of tens per pose):

1. Guesses: ``n_guesses + n_component_guesses`` configurations uniform in the seed box per pose, drawn from the
   pose's own generator (:func:`~.spec.pose_seed`), so a pose's guesses do not depend on the chunk it is in.
2. Reachability and the first start: the pose's first ``FIRST_ROUND`` guesses are solved (batched damped
   Gauss-Newton over the chunk, every row run to convergence or the iteration budget and frozen when converged,
   so a row's result does not depend on the batch); poses with none converged get the rest of their
   ``n_guesses``. No converged guess: not reachable. The first converged guess in order starts component 0.
3. Components: one family :func:`~torch_manifold.sample_manifold` per round traces one component of each pose
   still searching, from its start (``q0``, already on the manifold). The component guesses are solved once for
   the poses that need them; the next start of a pose is its first converged component guess farther than
   ``step`` from every sample of the pose, until ``max_components`` or no such guess is left.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import torch

from ..arrays import kernel_for
from ..errors import UnreachableTargetError
from ..sampling import ManifoldSamples, sample_manifold
from ..sampling.seeds import random_configurations, solve_guesses
from ..space import min_distance_within_groups, resolve_space

Tensor = torch.Tensor

FIRST_ROUND = 4
"""Guesses per pose solved first (the rest of ``n_guesses`` only for the poses none of them reached)."""
INIT_ITER = 100
DAMPING = 1e-3


@dataclass
class PoseSamples:
    """One pose's samples across its traced components (rows in path order per component)."""

    q: list[Tensor] = field(default_factory=list)
    rn: list[Tensor] = field(default_factory=list)
    component: list[Tensor] = field(default_factory=list)
    count: int = 0

    def samples(self, target: Tensor, settings: dict) -> ManifoldSamples:
        q, rn, comp = torch.cat(self.q), torch.cat(self.rn), torch.cat(self.component)
        return ManifoldSamples(q=q, residual_norm=rn, component=comp,
                               task_index=torch.zeros(q.shape[0], dtype=torch.long), targets=target[None],
                               n_components=self.count, method="newton", settings=dict(settings))


def pose_guesses(task, seeds: list[int], count: int) -> Tensor:
    """``(K, count, n)`` guesses, pose ``k``'s drawn from a generator seeded with ``seeds[k]``."""
    gen = torch.Generator(device=task.device)
    out = []
    for s in seeds:
        gen.manual_seed(int(s))
        out.append(random_configurations(task, count, gen))
    return torch.stack(out) if out else torch.zeros(0, count, task.n, dtype=task.dtype)


def _solve(kernel, space, targets: Tensor, q: Tensor, tol: float) -> tuple[Tensor, Tensor]:
    """``q (K, S, n)`` solved against ``targets (K, d)``: torch ``(K, S, n)`` configurations, ``(K, S)`` converged."""
    if q.shape[0] == 0 or q.shape[1] == 0:
        return q, torch.zeros(q.shape[:2], dtype=torch.bool)
    found = solve_guesses(kernel, kernel.array(targets), kernel.array(q), tol, INIT_ITER, DAMPING, space)
    return (kernel.tensor(found.q, targets).reshape(q.shape),
            torch.as_tensor(kernel.tensor(found.converged, targets)).reshape(q.shape[:2]).bool())


def chunk_manifolds(task, targets: Tensor, seeds: list[int], settings: dict) -> list[ManifoldSamples | None]:
    """The samples of every pose ``targets (K, value_dim)`` (None: not reachable); module docstring."""
    K = targets.shape[0]
    G0, G1 = int(settings["n_guesses"]), int(settings["n_component_guesses"])
    C, step, tol = int(settings["max_components"]), float(settings["step"]), float(settings["tol"])
    space = resolve_space(task, None, None)
    kernel = kernel_for(task, "auto")
    guesses = pose_guesses(task, seeds, G0 + (G1 if C > 1 else 0))
    k0 = min(G0, FIRST_ROUND)
    q, ok = _solve(kernel, space, targets, guesses[:, :k0], tol)
    lacking = torch.nonzero(~ok.any(1)).flatten()
    if G0 > k0 and lacking.numel():
        q_b, ok_b = _solve(kernel, space, targets[lacking], guesses[lacking, k0:G0], tol)
        q = torch.cat([q, guesses[:, k0:G0].clone()], 1)
        ok = torch.cat([ok, torch.zeros(K, G0 - k0, dtype=torch.bool)], 1)
        q[lacking, k0:], ok[lacking, k0:] = q_b, ok_b
    reached = ok.any(1)
    poses = {int(p): PoseSamples() for p in torch.nonzero(reached).flatten()}
    idx = torch.nonzero(reached).flatten()
    starts = q[idx, ok[idx].int().argmax(1)]
    pool_q: Tensor | None = None
    pool_t = torch.zeros(0, dtype=torch.long)
    settings_out: dict = {}
    while idx.numel():
        traced = _trace(task, targets[idx], starts, settings)
        if traced is None:
            break
        settings_out = traced.settings
        for j, p in enumerate(idx.tolist()):
            rows = traced.task_index == j
            ps = poses[p]
            comp = traced.component[rows]
            ps.q.append(traced.q[rows])
            ps.rn.append(traced.residual_norm[rows])
            ps.component.append(comp + ps.count)
            ps.count += int(comp.max()) + 1 if comp.numel() else 0
        want = torch.tensor([poses[p].count < C for p in idx.tolist()], dtype=torch.bool)
        if not bool(want.any()):
            break
        if pool_q is None:
            need = idx[want]
            pq, pok = _solve(kernel, space, targets[need], guesses[need, G0:], tol)
            flat_t = need[:, None].expand(pok.shape).reshape(-1)
            keep = pok.reshape(-1)
            pool_q, pool_t = pq.reshape(-1, task.n)[keep], flat_t[keep]
        idx, starts, pool_q, pool_t = _next(poses, idx[want], pool_q, pool_t, step, space)
    out: list[ManifoldSamples | None] = []
    for p in range(K):
        got = poses.get(p)
        out.append(None if got is None or not got.q or sum(x.shape[0] for x in got.q) == 0
                   else got.samples(targets[p], settings_out))
    return out


def _trace(task, targets: Tensor, starts: Tensor, st: dict) -> ManifoldSamples | None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return sample_manifold(task, targets, step=float(st["step"]), tol=float(st["tol"]), q0=starts[:, None],
                                   n_guesses=1, max_components=1, max_steps=int(st["max_steps"]),
                                   on_budget="ignore", on_unreachable="skip", seed=0)
        except UnreachableTargetError:
            return None


def _next(poses, searching: Tensor, pool_q: Tensor, pool_t: Tensor, step: float, space):
    """The poses that get another component, their starts, and the pool left (module docstring, item 3)."""
    alive = torch.isin(pool_t, searching)
    pool_q, pool_t = pool_q[alive], pool_t[alive]
    if pool_q.shape[0] == 0:
        return searching[:0], pool_q, pool_q, pool_t
    far = torch.zeros(pool_t.shape[0], dtype=torch.bool)
    for p in searching.tolist():  # each pose's pool against its own samples only (not the chunk's pairs)
        rows = torch.nonzero(pool_t == p).flatten()
        if rows.numel():
            s = torch.cat(poses[p].q).to(pool_q)
            dist = min_distance_within_groups(pool_q[rows], torch.zeros(rows.numel(), dtype=torch.long), s,
                                              torch.zeros(s.shape[0], dtype=torch.long), space)
            far[rows] = dist > step
    pool_q, pool_t = pool_q[far], pool_t[far]
    if pool_q.shape[0] == 0:
        return searching[:0], pool_q, pool_q, pool_t
    first = torch.ones(pool_t.shape[0], dtype=torch.bool)
    first[1:] = pool_t[1:] != pool_t[:-1]
    return pool_t[first], pool_q[first], pool_q[~first], pool_t[~first]


__all__ = ["chunk_manifolds", "pose_guesses", "FIRST_ROUND"]
