"""Local maxima of a criterion over manifold samples, per component: where the ascent starts.

A sample is a local maximum of its group (a component of one target's manifold) when no sample of the same group
within ``radius`` (periodic joint distance) has a larger value; ties go to the earlier row. Samples excluded
(``value = -inf``: in collision) are never chosen. Groups are padded into one batch, so a family of targets is
one set of tensor operations.
"""
from __future__ import annotations

import torch

from ..space import JointSpace

Tensor = torch.Tensor


def _padded(group: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Rows sorted by group and their slots: ``order (N,)``, ``slot (N,)`` within the group, ``ids (G,)``."""
    ids, counts = torch.unique(group, return_counts=True)
    order = torch.argsort(group, stable=True)
    starts = torch.cumsum(counts, 0) - counts
    dense = torch.repeat_interleave(torch.arange(ids.shape[0], device=group.device), counts)
    slot = torch.arange(group.shape[0], device=group.device) - starts[dense]
    return order, slot, ids


def local_maxima(q: Tensor, value: Tensor, group: Tensor, space: JointSpace, radius: float,
                 per_group: int, chunk: int = 1 << 22) -> tuple[Tensor, Tensor]:
    """Rows of the local maxima: ``(index (K,), group (K,))``, at most ``per_group`` per group, best first.

    ``q: (N, n)`` samples, ``value: (N,)`` (``-inf`` for excluded rows), ``group: (N,)`` long ids.
    """
    if q.shape[0] == 0:
        empty = torch.zeros(0, dtype=torch.long, device=q.device)
        return empty, empty
    order, slot, ids = _padded(group)
    dense = torch.searchsorted(ids, group[order])
    G, S, n = ids.shape[0], int(slot.max()) + 1, q.shape[1]
    Q = q.new_full((G, S, n), float("nan"))
    V = value.new_full((G, S), -float("inf"))
    Q[dense, slot], V[dense, slot] = q[order], value[order]
    is_max = torch.zeros(G, S, dtype=torch.bool, device=q.device)
    per = max(1, chunk // max(1, S * S * n))
    r2 = radius * radius
    for a in range(0, G, per):
        b = min(G, a + per)
        near = space.sqdist(Q[a:b, :, None, :], Q[a:b, None, :, :]) <= r2  # (g, S, S), NaN pads never near
        v = V[a:b]
        later = torch.arange(S, device=q.device)[None, :] > torch.arange(S, device=q.device)[:, None]
        beats = (v[:, None, :] > v[:, :, None]) | ((v[:, None, :] == v[:, :, None]) & ~later[None])
        beats = beats & ~torch.eye(S, dtype=torch.bool, device=q.device)[None]
        is_max[a:b] = ~(near & beats).any(-1) & torch.isfinite(v)
    score = torch.where(is_max, V, -float("inf"))
    k = min(per_group, S)
    top, pos = score.topk(k, dim=1)
    keep = torch.isfinite(top)
    rows_sorted = torch.full((G, S), -1, dtype=torch.long, device=q.device)
    rows_sorted[dense, slot] = order
    index = rows_sorted.gather(1, pos)[keep]
    return index, ids[:, None].expand(G, k)[keep]
