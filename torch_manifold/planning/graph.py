"""Graphs over manifold samples and shortest routes through them.

* :func:`path_edges`: a 1-D traversal's samples in path order, consecutive free samples linked (and the ends
  of a component whose ends meet: a closed loop);
* :func:`radius_edges`: free samples closer than a radius linked (k-D manifolds, and where start and goal
  join the graph);
* :class:`Graph` with :meth:`Graph.shortest_route` (Dijkstra on a binary heap) and edge removal, for the
  lazy scheme of the planners: route, densify and check the route's edges, drop the edges that failed, route
  again.
"""
from __future__ import annotations

import heapq
import math

import torch

from ..space import JointSpace

Tensor = torch.Tensor


class Graph:
    """Undirected weighted graph on ``N`` nodes (edges ``(i, j) -> weight``)."""

    def __init__(self, N: int) -> None:
        self.N = N
        self.adj: list[dict[int, float]] = [{} for _ in range(N)]

    def add_edges(self, i: Tensor, j: Tensor, w: Tensor) -> None:
        """Add the edges ``i[k] - j[k]`` with weights ``w[k]`` (the smaller weight wins for a repeated pair)."""
        for a, b, c in zip(i.tolist(), j.tolist(), w.tolist()):
            if a == b:
                continue
            if c < self.adj[a].get(b, math.inf):
                self.adj[a][b] = c
                self.adj[b][a] = c

    def remove_edge(self, a: int, b: int) -> None:
        self.adj[a].pop(b, None)
        self.adj[b].pop(a, None)

    @property
    def num_edges(self) -> int:
        return sum(len(a) for a in self.adj) // 2

    def shortest_route(self, source: int, goal: int) -> list[int] | None:
        """Node indices of a shortest route ``source -> goal`` (Dijkstra), ``None`` when they do not connect."""
        dist = [math.inf] * self.N
        prev = [-1] * self.N
        dist[source] = 0.0
        heap = [(0.0, source)]
        while heap:
            d, a = heapq.heappop(heap)
            if a == goal:
                break
            if d > dist[a]:
                continue
            for b, w in self.adj[a].items():
                nd = d + w
                if nd < dist[b]:
                    dist[b] = nd
                    prev[b] = a
                    heapq.heappush(heap, (nd, b))
        if not math.isfinite(dist[goal]):
            return None
        route = [goal]
        while route[-1] != source:
            route.append(prev[route[-1]])
        return route[::-1]

    def reachable(self, source: int) -> set[int]:
        """Every node connected to ``source``."""
        seen, stack = {source}, [source]
        while stack:
            a = stack.pop()
            for b in self.adj[a]:
                if b not in seen:
                    seen.add(b)
                    stack.append(b)
        return seen


def path_edges(q: Tensor, free: Tensor, closed: bool, space: JointSpace, close_within: float
               ) -> tuple[Tensor, Tensor, Tensor]:
    """Edges ``(i, j, w)`` between consecutive free samples of one path ``q: (L, n)`` (in path order).

    With ``closed`` the last and first samples are linked too when both are free and within ``close_within``.
    """
    L = q.shape[0]
    idx = torch.arange(L - 1, device=q.device)
    w = torch.linalg.vector_norm(space.wrap(q[1:] - q[:-1]), dim=-1)
    ok = free[:-1] & free[1:]
    i, j, w = idx[ok], idx[ok] + 1, w[ok]
    if closed and L > 2 and bool(free[0]) and bool(free[-1]):
        seam = float(space.sqdist(q[0], q[-1]).sqrt())
        if seam <= close_within:
            i = torch.cat((i, i.new_tensor([L - 1])))
            j = torch.cat((j, j.new_tensor([0])))
            w = torch.cat((w, w.new_tensor([seam])))
    return i, j, w


def radius_edges(a: Tensor, b: Tensor, radius: float, space: JointSpace, chunk: int = 1024
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """Pairs ``(i, j, w)`` with ``a[i]`` and ``b[j]`` closer than ``radius`` (``w`` their distance)."""
    out_i, out_j, out_w = [], [], []
    for start in range(0, a.shape[0], chunk):
        d2 = space.sqdist(a[start:start + chunk, None, :], b[None, :, :])
        i, j = (d2 < radius * radius).nonzero(as_tuple=True)
        out_i.append(i + start)
        out_j.append(j)
        out_w.append(d2[i, j].sqrt())
    if not out_i:
        e = torch.zeros(0, dtype=torch.long, device=a.device)
        return e, e, a.new_zeros(0)
    return torch.cat(out_i), torch.cat(out_j), torch.cat(out_w)
