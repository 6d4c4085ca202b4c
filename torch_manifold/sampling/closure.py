"""The tracer's memory of stored samples and its closure test.

A walker's new sample *closes* when it lies within ``beta`` of a stored sample that is far enough away
along the path: the walker's own samples of the last ``closure_skip - 1`` steps and, near the start, its
partner's first few samples (the other direction from the same start) never count; samples of other
starts always count. That ends a walk when the loop has closed or two walks have met.

Distances: periodic joints are embedded as ``(cos q, sin q)`` and the others kept as they are, so
``|e(a) - e(b)|^2 = sum_periodic 4 sin^2(dq / 2) + sum_other dq^2``: the chordal form of the wrapped
distance (equal to it to within ``dq^2 / 12`` relative, never larger), and all squared distances of the new
samples to the stored ones come from one batched matmul. Works on torch tensors and numpy arrays.
"""
from __future__ import annotations

from ..arrays import Array, Ops


def embedding_layout(xp: Ops, periodic: Array) -> tuple[Array, Array, bool, float]:
    """How samples are embedded for the closure test (module docstring): the indices of the periodic joints (their
    ``cos``, ``sin`` first) and of the others, whether every joint is periodic, and ``|e|^2`` over the periodic part
    (``2 x`` their count)."""
    return xp.nonzero(periodic), xp.nonzero(~periodic), bool(periodic.all()), 2.0 * float(periodic.sum())


class ClosureBank:
    """Stored samples of ``G`` groups of ``P`` walkers (walker ``p = 2 s + side``), one column block per step.

    Args:
        xp: the array vocabulary of the run; periodic: ``(n,)`` bool array (same type) of wrapped joints;
        like: an array of the run's dtype.

    Layout ``embT: (G, E, step * P + walker)`` (transposed, so the first ``k`` steps are one slice); samples
    that are not valid are stored as NaN, which never tests as close.
    """

    def __init__(self, xp: Ops, periodic: Array, G: int, P: int, max_steps: int, closure_skip: int,
                 like: Array) -> None:
        self.xp = xp
        self.per_idx, self.lin_idx, self.all_periodic, self.const = embedding_layout(xp, periodic)
        self.G, self.P = G, P
        self.E = 2 * len(self.per_idx) + len(self.lin_idx)
        self.max_steps = max_steps
        cap = min(max_steps + 1, 64)
        self.embT = xp.zeros((G, self.E, cap * P), like)
        self.sq = None if self.all_periodic else xp.zeros((G, 1, cap * P), like)
        self.skip = closure_skip
        self._like = like
        self._window: Array | None = None  # built by the first closure test (the compiled walk needs none)

    def _masks(self, P: int, max_steps: int, skip: int, like: Array) -> Array:
        """Static walker relations and the sliding window of own-path exclusions."""
        xp = self.xp
        p = xp.arange(P, like)
        self.same = (p[:, None] == p[None, :])[:, None, :]  # (P, 1, P): query walker, step, stored walker
        self.partner = ((p[:, None] ^ 1) == p[None, :])[:, None, :]
        self.other = ~(self.same | self.partner)
        self.tail = tail = max(skip - 1, 0)
        # from step `skip` on, a stored step j counts for every walker but its own while j > k - skip:
        # the mask of step k is the last k P columns of `window`
        own_tail = xp.concat([~self.same[:, 0, :]] * tail, -1) if tail else xp.flags((P, 0), like)
        self.steps = xp.arange(max_steps + 1, like).reshape(1, -1, 1)
        return xp.concat((xp.flags((P, max_steps * P), like, True), own_tail), -1)

    def embed(self, q: Array) -> Array:
        """``q: (G, P, n)`` -> embedded ``(G, P, E)``."""
        xp = self.xp
        if self.all_periodic:
            return xp.concat((xp.cos(q), xp.sin(q)), -1)
        qp, ql = q[..., self.per_idx], q[..., self.lin_idx]
        return xp.concat((xp.cos(qp), xp.sin(qp), ql), -1)

    def _lin_sq(self, e: Array) -> Array:  # |e|^2 of the non-periodic part, plus half the periodic constant
        lin = e[..., 2 * len(self.per_idx):]
        return (lin * lin).sum(-1) + 0.5 * self.const

    def reserve(self, k: int) -> None:
        """Make room for the samples of steps ``0 .. k`` (at most ``max_steps``)."""
        while (min(k, self.max_steps) + 1) * self.P > self.embT.shape[-1]:
            self._grow()

    def store(self, k: int, e: Array, valid: Array | None) -> None:
        """Store embedded samples ``e: (G, P, E)`` as step ``k``; ``valid: (G, P)`` bool or None (all valid)."""
        self.reserve(k)
        if valid is not None:
            e = self.xp.where(valid[..., None], e, float("nan"))
        cols = slice(k * self.P, (k + 1) * self.P)
        self.embT[:, :, cols] = self.xp.mT(e)
        if self.sq is not None:
            self.sq[:, 0, cols] = self._lin_sq(e)

    def _grow(self) -> None:
        xp = self.xp
        extra = min(self.embT.shape[-1], (self.max_steps + 1) * self.P - self.embT.shape[-1])
        self.embT = xp.concat((self.embT, xp.zeros((self.G, self.E, extra), self.embT)), -1)
        if self.sq is not None:
            self.sq = xp.concat((self.sq, xp.zeros((self.G, 1, extra), self.sq)), -1)

    def eligible(self, k: int) -> Array:
        """``(P, k P)`` bool: which stored (step, walker) pairs count for each walker's sample of step ``k``."""
        if self._window is None:
            self._window = self._masks(self.P, self.max_steps, self.skip, self._like)
        if k >= self.skip:
            return self._window[:, (self.max_steps + self.tail - k) * self.P:]
        near = self.partner & (self.steps[:, :k] >= self.skip - k)  # own samples: none yet count
        return (near | self.other).reshape(self.P, k * self.P)

    def hits(self, e: Array, k: int, beta: float) -> Array:
        """``(G, P, k, P)`` bool: which eligible stored samples lie within ``beta`` of the new samples ``e: (G, P, E)``
        of step ``k``."""
        dots = e @ self.embT[:, :, : k * self.P]  # (G, P, k P)
        if self.sq is None:  # |e|^2 = const for every sample: d^2 = const - 2 e.e' < beta^2
            close = dots > 0.5 * (self.const - beta * beta)
        else:
            close = (self._lin_sq(e)[..., None] + self.sq[:, :, : k * self.P] - 2.0 * dots) < beta * beta
        return (close & self.eligible(k)).reshape(self.G, self.P, k, self.P)
