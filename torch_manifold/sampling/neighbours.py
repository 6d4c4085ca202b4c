"""Radius queries on a growing sample set with memory ``O(N n)``: "is any stored sample within ``r``?"

The frontier of a k-dimensional manifold asks, every wave, which of its ``C`` candidates lie within the
de-duplication radius of the ``N`` samples stored so far (of the same start). A dense ``(C, N, n)`` block
is quadratic in memory; here the stored samples are kept sorted by one *key* coordinate (the one with the
largest spread, periodic distance aware) and the candidates, sorted the same way, are processed in small
blocks: a block whose keys span ``[a, b]`` only meets the stored samples whose key lies in
``[a - r, b + r]`` (plus the wrapped-around stretch for a periodic key), one contiguous slice of the
sorted set. Memory is ``O(block * slice)``, bounded by ``chunk``; time shrinks with the key's spread.

Distances are chordal on wrapped joints (``4 sin^2(dq / 2)`` per joint, as in the tracer's closure test;
never larger than the wrapped distance): samples are embedded once as ``(cos q, sin q)`` on wrapped joints,
so a block of squared distances is one matmul.
"""
from __future__ import annotations

import math

import torch

from ..space import JointSpace

Tensor = torch.Tensor

_GROUP_STRIDE = 64.0  # key offset between groups: far beyond any key span (wrapped angles, metres)


class SortedSamples:
    """Samples ``(N, n)`` with group ids ``(N,)``, kept sorted by ``group * stride + q[:, key]``."""

    def __init__(self, space: JointSpace, radius: float, block: int = 64, chunk: int = 1 << 22) -> None:
        self.space = space
        self.radius = float(radius)
        self.block = int(block)
        self.chunk = int(chunk)
        self.q: Tensor | None = None
        self.g: Tensor | None = None
        self.key_dim = 0

    def add(self, q: Tensor, g: Tensor) -> None:
        """Store ``q: (M, n)`` with groups ``g: (M,)`` (re-sorting by the widest coordinate)."""
        q_all = q if self.q is None else torch.cat((self.q, q))
        g_all = g if self.g is None else torch.cat((self.g, g))
        self.key_dim = _widest_coordinate(q_all, self.space)
        order = torch.argsort(self._keys(q_all, g_all), stable=True)
        self.q, self.g = q_all[order], g_all[order]
        self.emb = embed(self.q, self.space)
        self.sq = (self.emb * self.emb).sum(-1)
        self.sorted_keys = self._keys(self.q, self.g)

    def _keys(self, q: Tensor, g: Tensor) -> Tensor:
        return g.to(q.dtype) * _GROUP_STRIDE + q[:, self.key_dim]

    def _periodic_key(self) -> bool:
        return bool(self.space.periodic[self.key_dim])

    def _slice(self, lo: float, hi: float) -> tuple[int, int]:
        a = int(torch.searchsorted(self.sorted_keys, torch.tensor(lo, dtype=self.sorted_keys.dtype)))
        b = int(torch.searchsorted(self.sorted_keys, torch.tensor(hi, dtype=self.sorted_keys.dtype), right=True))
        return a, b

    def _candidates_for(self, keys: Tensor, group_lo: int, group_hi: int) -> Tensor:
        """Indices of stored samples whose key can be within ``radius`` of a key in ``keys`` (sorted)."""
        r = self.radius
        lo, hi = float(keys[0]) - r, float(keys[-1]) + r
        spans = [self._slice(lo, hi)]
        if self._periodic_key():  # a block near +-pi also meets the other end of the circle
            for g in range(group_lo, group_hi + 1):
                base = g * _GROUP_STRIDE
                if lo < base - math.pi:
                    spans.append(self._slice(lo + 2 * math.pi, base + math.pi))
                if hi > base + math.pi:
                    spans.append(self._slice(base - math.pi, hi - 2 * math.pi))
        idx = [torch.arange(a, b, device=keys.device) for a, b in spans if b > a]
        return torch.cat(idx) if idx else torch.zeros(0, dtype=torch.long, device=keys.device)

    def any_within(self, x: Tensor, gx: Tensor) -> Tensor:
        """``(C,)`` bool: some stored sample of the same group lies within ``radius`` of each row of ``x: (C, n)``."""
        out = torch.zeros(x.shape[0], dtype=torch.bool, device=x.device)
        if self.q is None or x.shape[0] == 0:
            return out
        assert self.g is not None
        keys = self._keys(x, gx)
        order = torch.argsort(keys)
        for s in range(0, x.shape[0], self.block):
            rows = order[s:s + self.block]
            kb = keys[rows]
            cand = self._candidates_for(kb, int(gx[rows].min()), int(gx[rows].max()))
            if cand.numel():
                out[rows] = self._close_any(embed(x[rows], self.space), gx[rows], cand)
        return out

    def _close_any(self, xe: Tensor, gx: Tensor, cand: Tensor) -> Tensor:
        """``(b,)`` bool: any stored row ``cand`` within ``radius`` of the embedded rows ``xe`` (same group)."""
        assert self.g is not None
        hit = torch.zeros(xe.shape[0], dtype=torch.bool, device=xe.device)
        step = max(1, self.chunk // max(1, xe.shape[0]))
        x_sq = (xe * xe).sum(-1, keepdim=True)
        r2 = self.radius * self.radius
        for a in range(0, cand.numel(), step):
            c = cand[a:a + step]
            d2 = torch.addmm(x_sq + self.sq[c], xe, self.emb[c].t(), alpha=-2.0)
            hit |= ((d2 < r2) & (gx[:, None] == self.g[c][None, :])).any(1)
        return hit


def embed(q: Tensor, space: JointSpace) -> Tensor:
    """``(cos q, sin q)`` on wrapped joints, ``q`` elsewhere: ``(B, n) -> (B, E)`` (chordal distances)."""
    if space.none:
        return q
    per = space.periodic.to(q.device)
    return torch.cat((torch.cos(q[:, per]), torch.sin(q[:, per]), q[:, ~per]), -1)


def _widest_coordinate(q: Tensor, space: JointSpace) -> int:
    """The coordinate with the largest spread (circular spread ``pi sqrt(1 - |mean e^{iq}|^2)`` on wrapped joints)."""
    if q.shape[0] < 2:
        return 0
    spread = q.std(0)
    if not space.none:
        R = torch.sqrt(torch.cos(q).mean(0) ** 2 + torch.sin(q).mean(0) ** 2).clamp(max=1.0)
        spread = torch.where(space.periodic.to(q.device), math.pi * torch.sqrt(1.0 - R * R), spread)
    return int(torch.argmax(spread))


def first_of_close_pairs(x: Tensor, g: Tensor, radius: float, space: JointSpace, block: int = 64) -> Tensor:
    """``keep: (C,)`` bool: drop a row when an earlier row (lower index) of the same group lies within ``radius``.

    Rows are compared in blocks against the rows near them in the widest coordinate, so memory stays
    ``O(block * neighbours * n)`` instead of ``(C, C, n)``.
    """
    C = x.shape[0]
    keep = torch.ones(C, dtype=torch.bool, device=x.device)
    if C <= 1:
        return keep
    index = SortedSamples(space, radius, block)
    index.add(x, g)
    keys = index._keys(x, g)
    order = torch.argsort(keys, stable=True)  # slot of the sorted copy -> row of x (the same order as add's)
    r2 = radius * radius
    for s in range(0, C, block):
        rows = order[s:s + block]
        cand = index._candidates_for(keys[rows], int(g[rows].min()), int(g[rows].max()))
        if cand.numel() == 0:
            continue
        other = order[cand]  # rows of x in the window
        xe, oe = embed(x[rows], space), index.emb[cand]
        d2 = torch.addmm((xe * xe).sum(-1, keepdim=True) + index.sq[cand], xe, oe.t(), alpha=-2.0)
        close = (d2 < r2) & (g[rows][:, None] == g[other][None, :]) & (other[None, :] < rows[:, None])
        keep[rows] = ~close.any(1)
    return keep
