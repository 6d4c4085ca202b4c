"""Collision-aware samples: which samples are free, their clearance, and the free arcs as components.

The traversal itself ignores geometry: it walks through collisions so that the free arcs beyond a blocked
stretch are still found. Afterwards every sample is checked once (batched) and the free samples of each
traced component are split into *free components*:

* a 1-D component (samples in path order) splits into maximal runs of free samples; on a closed loop the
  run that ends the path joins the run that starts it;
* a k-D component splits into the connected components of the graph that links free samples closer than
  ``link`` (1.5 steps by default).

Blocked stretches (runs of samples in collision) are reported in ``settings["blocked"]``.
"""
from __future__ import annotations

from typing import Any, Callable

import torch

from ..errors import ManifoldTypeError
from ..space import JointSpace
from .samples import ManifoldSamples

Tensor = torch.Tensor


def check_collision(collision: Any, q: Tensor, margin: float = 0.0) -> tuple[Tensor, Tensor | None]:
    """``free (B,)`` bool and, when the checker reports distances, ``clearance (B,)`` of ``q: (B, n)``.

    ``collision`` is a :class:`~torch_manifold.collision.CollisionModel` (signed distance, ``is_free``) or any
    callable ``q -> (B,)`` returning bools (free) or signed distances in metres (free when ``> margin``).
    """
    if not callable(collision):
        raise ManifoldTypeError(f"collision must be a CollisionModel or a callable q -> (B,), "
                                f"got {type(collision).__name__}")
    with torch.no_grad():
        out = collision(q)
    if not isinstance(out, torch.Tensor) or out.shape != (q.shape[0],):
        raise ManifoldTypeError(f"collision(q) must return a (B,) tensor for q of shape {tuple(q.shape)}, got "
                                f"{type(out).__name__} {tuple(getattr(out, 'shape', ()))}")
    if out.dtype == torch.bool:
        return out, None
    return out > margin, out


def _runs(free: Tensor) -> list[tuple[int, int]]:
    """``[start, end)`` index ranges of the maximal runs of True in ``free: (L,)``."""
    f = free.to(torch.int8)
    edges = torch.diff(torch.cat((f.new_zeros(1), f, f.new_zeros(1))))
    starts = (edges == 1).nonzero().reshape(-1).tolist()
    ends = (edges == -1).nonzero().reshape(-1).tolist()
    return list(zip(starts, ends))


def _path_components(free: Tensor, closed: bool) -> tuple[Tensor, list[tuple[int, int]]]:
    """Free-arc label per sample of one path (``-1`` in collision) and the blocked runs ``[start, end)``."""
    label = torch.full(free.shape, -1, dtype=torch.long, device=free.device)
    for k, (a, b) in enumerate(_runs(free)):
        label[a:b] = k
    if closed and bool(free[0]) and bool(free[-1]) and int(label[-1]) != int(label[0]):
        label[label == label[-1]] = int(label[0])  # the loop's last run continues its first
    blocked = _runs(~free)
    labels = torch.unique(label[label >= 0], sorted=True)
    remap = torch.full((int(label.max()) + 2,), -1, dtype=torch.long, device=free.device)
    remap[labels] = torch.arange(labels.numel(), device=free.device)
    return torch.where(label >= 0, remap[label.clamp_min(0)], label), blocked


def _graph_components(q: Tensor, link: float, space: JointSpace) -> Tensor:
    """Connected components ``(N,)`` of the graph linking rows of ``q: (N, n)`` closer than ``link``."""
    N = q.shape[0]
    label = torch.arange(N, device=q.device)
    if N <= 1:
        return label
    for _ in range(64):  # label propagation: each sample takes the smallest label within reach
        new = label.clone()
        for a in range(0, N, 1024):
            close = space.sqdist(q[a:a + 1024, None, :], q[None, :, :]) < link * link
            cand = torch.where(close, label[None, :], N)
            new[a:a + 1024] = torch.minimum(new[a:a + 1024], cand.amin(1))
        if torch.equal(new, label):
            break
        label = new
    return torch.unique(label, return_inverse=True)[1]


def mark_free(samples: ManifoldSamples, collision: Any, space: JointSpace, margin: float = 0.0,
              by_path: bool = True, link: float | None = None) -> ManifoldSamples:
    """Check every sample against ``collision`` and split the components into free components (module docstring).

    ``by_path``: the samples of a component are one path in order (a single-start 1-D traversal), so it
    splits into runs; otherwise into the connected components of the ``link`` graph.

    Sets ``samples.free (N,)``, ``samples.clearance (N,)`` (None for a bool checker), ``samples.free_component
    (N,)`` (per target, ``-1`` in collision), ``settings["free_components_per_target"] (T,)`` and
    ``settings["blocked"]``: ``(target, component, first_sample, end_sample)`` of every blocked run in path order.
    """
    free, clearance = check_collision(collision, samples.q, margin)
    free_comp = torch.full_like(samples.component, -1)
    blocked: list[tuple[int, int, int, int]] = []
    T = samples.targets.shape[0]
    counts = torch.zeros(T, dtype=torch.long, device=samples.q.device)
    closed = samples.settings.get("closed")
    one_d = by_path
    link = 1.5 * float(samples.settings.get("step", 0.5)) if link is None else float(link)
    keys = samples.task_index * (int(samples.component.max()) + 1 if len(samples) else 1) + samples.component
    for key in torch.unique(keys).tolist():
        rows = (keys == key).nonzero().reshape(-1)
        t = int(samples.task_index[rows[0]])
        c = int(samples.component[rows[0]])
        if one_d:
            is_closed = closed is not None and bool(closed[t])
            label, runs = _path_components(free[rows], is_closed)
            blocked += [(t, c, int(rows[a]), int(rows[b - 1]) + 1) for a, b in runs]
        else:
            label = torch.full((rows.numel(),), -1, dtype=torch.long, device=rows.device)
            fr = free[rows]
            if bool(fr.any()):
                label[fr] = _graph_components(samples.q[rows][fr], link, space)
        free_comp[rows] = torch.where(label >= 0, label + counts[t], label)
        counts[t] += int(label.max()) + 1 if bool((label >= 0).any()) else 0
    samples.free, samples.clearance, samples.free_component = free, clearance, free_comp
    samples.settings.update(free_components_per_target=counts, blocked=blocked, collision_margin=margin)
    return samples


CollisionCheck = Callable[[Tensor], Tensor]
