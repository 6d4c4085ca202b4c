"""Step 1 of :func:`~torch_manifold.planning.plan_to_manifold`: the goal configurations it aims at.

The given ``goals`` (checked: finite ``(K, n)`` rows), else the field's own ``samples`` nearest to the start,
else configurations drawn from the field by :func:`~torch_manifold.manifold_solutions`; only free rows inside
the joint limits are kept, those clear of the collision hinge preferred, ``k`` of the ``3 k`` nearest to the
start spread by farthest-point selection.
"""
from __future__ import annotations

from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..field import check_device, field_samples
from ..space import JointSpace
from .collision import Clearance

Tensor = torch.Tensor


def check_goals(goals: Any, n: int, start: Tensor) -> Tensor:
    """``goals`` as finite ``(K, n)`` rows in the start's dtype and device (one ``(n,)`` goal as ``K = 1``)."""
    if not isinstance(goals, torch.Tensor):
        raise ManifoldTypeError(f"goals must be a torch.Tensor of shape (K, {n}), got {type(goals).__name__}")
    if goals.dim() == 1:
        goals = goals[None]
    if goals.dim() != 2 or goals.shape[1] != n or goals.shape[0] == 0:
        raise ManifoldError(f"goals must be configurations of shape (K, {n}) with K >= 1, got {tuple(goals.shape)}")
    if not goals.is_floating_point() or not bool(torch.isfinite(goals).all()):
        bad = int((~torch.isfinite(goals.double())).any(-1).sum()) if goals.is_floating_point() else goals.shape[0]
        raise ManifoldError(f"goals must be finite floating-point configurations: {bad} of {goals.shape[0]} rows "
                            f"are not (dtype {goals.dtype})")
    check_device(goals, start.device, "goals", "q_start")
    return goals.detach().to(start.dtype)


def reach_goals(field, start: Tensor, goals: Tensor | None, task, tgt: Tensor | None, clearance: Clearance,
           space: JointSpace, k: int, seed: int | None, roomy: float) -> tuple[Tensor, str | None]:
    """``k`` free goal configurations near ``start`` (step 1) or why there are none; goals with clearance above
    ``roomy`` (outside the collision hinge) are preferred when the checker reports distances."""
    from ..projection import farthest_point_indices

    if goals is not None:
        cand, dist = _usable(goals, clearance, space)
        if cand.shape[0] == 0:
            return start[None], "none of the given goals is free and inside the joint limits"
    else:
        cand, dist = _known_goals(field, start, clearance, space, 3 * k, roomy)
        if cand.shape[0] == 0:
            cand, why = _drawn_goals(field, start, task, tgt, clearance, k, seed)
            if why:
                return start[None], why
            dist = clearance.check(cand)[1]
    if dist is not None and bool((dist > roomy).any()):
        cand = cand[dist > roomy]
    near = cand[torch.argsort(space.sqdist(cand, start[None]))[:3 * k]]  # the nearest, spread out
    picked = near[farthest_point_indices(near, k)]
    d = space.sqdist(picked[:, None], picked[None])
    keep = ~torch.triu(d < 1e-4, diagonal=1).any(0)  # drop repeats (within 0.01 rad of an earlier pick)
    return picked[keep], None


def _usable(cand: Tensor, clearance: Clearance, space: JointSpace) -> tuple[Tensor, Tensor | None]:
    """The rows of ``cand: (K, n)`` that are free and inside the limits, and their clearance (``None`` when the
    checker reports none)."""
    cand = cand[space.inside(cand)]
    free, dist = clearance.check(cand)
    return cand[free], None if dist is None else dist[free]


def _known_goals(field, start: Tensor, clearance: Clearance, space: JointSpace, want: int,
                 roomy: float) -> tuple[Tensor, Tensor | None]:
    """Goal candidates from the field's own ``samples`` (:func:`~torch_manifold.field.field_samples`), nearest to
    ``start`` first, checked in growing chunks until ``want`` of them have clearance above ``roomy`` (free, for a
    checker without distances) or all were checked: ``(K, n)`` free rows and their clearance; empty when the
    field has no samples or none is usable."""
    known = field_samples(field, start.shape[0])
    if known is None or known.shape[0] == 0:
        return start[:0], None
    known = known.to(device=start.device, dtype=start.dtype)
    known = known[torch.argsort(space.sqdist(known, start[None]))]
    rows, dists, found, chunk, at = [], [], 0, max(4 * want, 64), 0
    while at < known.shape[0] and found < want:
        cand, dist = _usable(known[at:at + chunk], clearance, space)
        rows.append(cand)
        if dist is not None:
            dists.append(dist)
        found += cand.shape[0] if dist is None else int((dist > roomy).sum())
        at, chunk = at + chunk, 2 * chunk
    return torch.cat(rows), torch.cat(dists) if dists else None


def _drawn_goals(field, start: Tensor, task, tgt: Tensor | None, clearance: Clearance, k: int,
                 seed: int | None) -> tuple[Tensor, str | None]:
    """Goal candidates drawn from the field by :func:`~torch_manifold.manifold_solutions` (a field without usable
    samples), or why there are none."""
    from ..projection import manifold_solutions

    gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
    try:
        sol = manifold_solutions(field, max(4 * k, 16), task=task, target=None if tgt is None else tgt[0],
                                 generator=gen, dtype=start.dtype, device=start.device,
                                 collision=clearance.free if clearance.active else None)
    except RuntimeError as err:
        return start[None], (f"no free goal configuration on the manifold was found ({err}); the planner draws "
                             f"max(4 n_candidates, 16) = {max(4 * k, 16)} starts: raise n_candidates, or pass goals= "
                             "(free configurations on the manifold)")
    return sol.q, None
