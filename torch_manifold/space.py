"""Differences, distances and wrapping on the configuration space with periodic joints."""
from __future__ import annotations

import math

import torch

from .errors import ManifoldError

Tensor = torch.Tensor

_TWO_PI = 2.0 * math.pi


def wrap_difference(diff: Tensor, periodic: Tensor | None) -> Tensor:
    """Wrap a difference ``(..., n)`` to ``[-pi, pi)`` on periodic joints.

    ``periodic``: ``(n,)`` bool, or ``None`` when every joint is periodic (the fast path).
    """
    wrapped = torch.remainder(diff + math.pi, _TWO_PI) - math.pi
    if periodic is None:
        return wrapped
    return torch.where(periodic, wrapped, diff)


class JointSpace:
    """Which joints wrap, resolved once so the hot loops do the fewest ops.

    ``periodic``: ``(n,)`` bool mask. ``mask`` is ``None`` when every joint wraps and
    ``wrap`` is then a single remainder; when no joint wraps ``wrap`` is the identity.
    """

    def __init__(self, periodic: Tensor) -> None:
        self.periodic = periodic
        self.all = bool(periodic.all())
        self.none = not bool(periodic.any())
        self.mask = None if self.all else periodic

    def wrap(self, q: Tensor) -> Tensor:
        """``q: (..., n)`` with periodic joints wrapped to ``[-pi, pi)``."""
        if self.none:
            return q
        return wrap_difference(q, self.mask)

    def sqdist(self, a: Tensor, b: Tensor) -> Tensor:
        """Squared periodic distance with broadcasting over leading dims."""
        d = a - b
        if not self.none:
            d = wrap_difference(d, self.mask)
        return (d * d).sum(-1)


def resolve_periodic(task, periodic: Tensor | bool | None) -> JointSpace:
    """``None``: the task's ``periodic`` buffer; ``True``/``False``: all/no joints; or a ``(n,)`` mask."""
    if periodic is None:
        mask = task.periodic
    elif isinstance(periodic, bool):
        mask = torch.full((task.n,), periodic, dtype=torch.bool, device=task.device)
    else:
        mask = torch.as_tensor(periodic, dtype=torch.bool, device=task.device)
        if mask.shape != (task.n,):
            raise ManifoldError(f"periodic must be a bool or have shape ({task.n},), got {tuple(mask.shape)}")
    return JointSpace(mask)


def min_distance_within_groups(
    x: Tensor, gx: Tensor, s: Tensor, gs: Tensor, space: JointSpace, chunk: int = 1 << 22
) -> Tensor:
    """For each row of ``x: (Q, n)`` the periodic distance to the nearest row of ``s: (N, n)``
    with the same group id (``gx: (Q,)``, ``gs: (N,)``); ``inf`` where the group has no rows.

    Works in chunks of about ``chunk`` pairwise entries so memory stays bounded.
    """
    Q = x.shape[0]
    out = x.new_full((Q,), float("inf"))
    if Q == 0 or s.shape[0] == 0:
        return out
    rows = max(1, chunk // max(1, s.shape[0] * x.shape[1]))
    for a in range(0, Q, rows):
        b = min(Q, a + rows)
        d2 = space.sqdist(x[a:b, None, :], s[None, :, :])
        d2 = torch.where(gx[a:b, None] == gs[None, :], d2, torch.inf)
        out[a:b] = d2.amin(1)
    return out.sqrt()
