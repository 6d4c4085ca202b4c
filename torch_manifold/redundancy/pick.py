"""From refined candidates to the optimum of every component and every target, with the reasons of failures."""
from __future__ import annotations

from typing import Any

import torch

from ..space import JointSpace

Tensor = torch.Tensor


def best_per_group(group: Tensor, value: Tensor, ok: Tensor, groups: int) -> Tensor:
    """``(groups,)`` the row of each group with the best ``value`` among its ``ok`` rows (else its best row;
    ``-1`` for a group without rows). ``group, value, ok: (K,)``."""
    if value.shape[0] == 0:
        return torch.full((groups,), -1, dtype=torch.long, device=value.device)
    order = torch.argsort(-value, stable=True)  # best value first, then: ok rows before the others
    order = order[torch.argsort((~ok[order]).to(torch.int8), stable=True)]
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.shape[0], device=order.device)
    first = torch.full((groups,), order.shape[0], dtype=torch.long, device=value.device)
    first = first.scatter_reduce(0, group, rank, reduce="amin")
    return torch.where(first < order.shape[0], order[first.clamp(max=order.shape[0] - 1)], -1)


def _final_checks(task, targets: Tensor, owner: Tensor, q: Tensor, success_tol: float, free, space: JointSpace):
    """``(residual (K,), ok (K,))``: the residual recomputed at ``q`` and whether the row is exact, inside, free."""
    with torch.no_grad():
        r = torch.linalg.vector_norm(task.linearize(q, targets[owner])[0], dim=-1)
    ok = (r <= success_tol) & space.inside(q)
    if free is not None and q.shape[0]:
        ok = ok & free(q)[0]
    return r, ok


def result_fields(task, targets: Tensor, picked, usable: Tensor | None, unreachable: Any, C: int, samples,
                  success_tol: float, free, space: JointSpace) -> dict[str, Any]:
    """The fields of a family's :class:`~.optimum.ManifoldOptimum` (leading ``T``)."""
    T, n, dev, dt = targets.shape[0], task.n, targets.device, targets.dtype
    C = max(C, 1)
    comp_q = torch.full((T, C, n), float("nan"), dtype=dt, device=dev)
    comp_v = torch.full((T, C), -float("inf"), dtype=dt, device=dev)
    comp_ok = torch.zeros(T, C, dtype=torch.bool, device=dev)
    comp_r = torch.full((T, C), float("nan"), dtype=dt, device=dev)
    comp_acc = torch.zeros(T, C, dtype=torch.long, device=dev)
    n_samples = torch.zeros(T, dtype=torch.long, device=dev)
    n_cand = torch.zeros(T, dtype=torch.long, device=dev)
    iterations = 0
    if picked is not None:
        grp, owner, (res, _) = picked
        r, ok = _final_checks(task, targets, owner, res.q, success_tol, free, space)
        rows = best_per_group(grp, res.value, ok, T * C)
        has = rows >= 0
        flat = lambda x: x.view(T * C, *x.shape[2:])  # noqa: E731
        flat(comp_q)[has], flat(comp_v)[has], flat(comp_ok)[has] = res.q[rows[has]], res.value[rows[has]], ok[rows[has]]
        flat(comp_r)[has], flat(comp_acc)[has] = r[rows[has]], res.accepted[rows[has]]
        n_samples = torch.bincount(samples.task_index, minlength=T)
        n_cand = torch.bincount(owner, minlength=T)
        iterations = res.iterations
    best = torch.argsort(-comp_v, dim=1, stable=True)
    best = best.gather(1, torch.argsort((~comp_ok.gather(1, best)).to(torch.int8), dim=1, stable=True))[:, 0]
    at = torch.arange(T, device=dev)
    success = comp_ok[at, best]
    reason = [_reason(t, bool(success[t]), unreachable, usable, samples, picked is not None) for t in range(T)]
    return dict(q=comp_q[at, best], value=comp_v[at, best], residual=comp_r[at, best], success=success,
                reason=reason, component_q=comp_q, component_value=comp_v, component_success=comp_ok,
                n_samples=n_samples, n_candidates=n_cand, iterations=iterations, accepted_steps=comp_acc[at, best])


def _reason(t: int, success: bool, unreachable: Any, usable: Tensor | None, samples, searched: bool) -> str:
    if success:
        return ""
    if isinstance(unreachable, dict):
        return f"unreachable: {unreachable[t]}"
    if t in unreachable or samples is None or not bool((samples.task_index == t).any()):
        return "unreachable: no initial guess reached the target (sample_manifold found no solution)"
    mine = samples.task_index == t
    if usable is not None and not bool(usable[mine].any()):
        return f"blocked: all {int(mine.sum())} samples of the manifold are in collision"
    return ("not refined: no local maximum could be made exact, inside the limits and free (residual above "
            "success_tol)" if searched else "not searched")
