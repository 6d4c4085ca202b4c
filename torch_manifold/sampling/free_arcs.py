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

import math
from typing import Any, Callable

import numpy as np
import torch

from ..errors import CollisionError, ManifoldTypeError
from ..space import JointSpace
from .samples import ManifoldSamples

Tensor = torch.Tensor


def check_collision(collision: Any, q: Tensor, margin: float = 0.0) -> tuple[Tensor, Tensor | None]:
    """``free (B,)`` bool and, when the checker reports distances, ``clearance (B,)`` of ``q: (B, n)``.

    ``collision`` is a :class:`~torch_manifold.collision.CollisionModel` (signed distance, ``is_free``) or any
    callable ``q -> (B,)`` returning bools (free) or signed distances in metres (free when ``> margin``; a
    checker with ``decide_free(q, distances, margin)``, as a ``CollisionModel`` with its narrow phase, decides).
    A NaN distance raises :class:`~torch_manifold.errors.CollisionError` (:func:`refuse_nan_distances`).
    """
    if not callable(collision):
        raise ManifoldTypeError(f"collision must be a CollisionModel or a callable q -> (B,), "
                                f"got {type(collision).__name__}")
    if not math.isfinite(margin):  # NaN > margin is False: every row would count as in collision
        raise CollisionError(f"collision_margin must be a finite number of metres, got {margin!r}")
    with torch.no_grad():
        out = collision(q)
    if not isinstance(out, torch.Tensor) or out.shape != (q.shape[0],):
        raise ManifoldTypeError(f"collision(q) must return a (B,) tensor for q of shape {tuple(q.shape)}, got "
                                f"{type(out).__name__} {tuple(getattr(out, 'shape', ()))}")
    if out.dtype == torch.bool:
        return out, None
    refuse_nan_distances(out, q)
    decide = getattr(collision, "decide_free", None)  # a CollisionModel's narrow phase decides its overshoot band
    return (out > margin if decide is None else decide(q, out, margin)), out


def refuse_nan_distances(dist: Tensor, q: Tensor) -> None:
    """Raise :class:`~torch_manifold.errors.CollisionError` when a checker's signed distances ``dist: (B,)`` of
    ``q: (B, n)`` hold a NaN: ``NaN > margin`` is False, so each such row would silently count as in collision."""
    nan = torch.isnan(dist)
    if bool(nan.any()):
        k = int(nan.nonzero()[0, 0])
        row = ", ".join(f"{float(v):.4g}" for v in q[k].tolist())
        raise CollisionError(f"the collision checker returned NaN signed distances for {int(nan.sum())} of "
                             f"{dist.shape[0]} configurations (first: q = [{row}]); a checker must return a number "
                             "(or bools) for every configuration")


def label_paths(keys: np.ndarray, free: np.ndarray, closed: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """Free arcs of paths, all at once: the rows of each ``keys`` value form one path, in row order.

    Args:
        keys: ``(N,)`` the path of every row; free: ``(N,)`` bool; closed: ``(N,)`` bool, the row's path is a
            closed loop (its last run of free rows continues its first).

    Returns:
        ``label (N,)``: the free arc of every row, numbered from 0 within its path (``-1`` in collision);
        ``path (N,)``: the path of every row, numbered by increasing key; ``arcs (G,)``: free arcs per path;
        ``blocked``: ``(first_row, end_row)`` of every run of rows in collision, paths in key order.
    """
    order = np.argsort(keys, kind="stable")
    k, f = keys[order], free[order]
    head = np.r_[True, k[1:] != k[:-1]]  # first row of each path
    tail = np.r_[head[1:], True]
    path = np.cumsum(head) - 1
    heads, tails = np.flatnonzero(head), np.flatnonzero(tail)
    opens = f & (head | ~np.r_[False, f[:-1]])  # a free run starts here
    runs = np.cumsum(opens)
    label = np.where(f, runs - (runs - opens)[heads][path] - 1, -1)
    arcs = np.add.reduceat(opens.astype(np.int64), heads)
    join = closed[order][heads] & f[heads] & f[tails] & (arcs > 1)
    if join.any():  # the loop's last run continues its first (the last run holds the path's largest label)
        label[join[path] & (label == label[tails][path])] = 0
        arcs = arcs - join
    stuck = ~f
    b_open = np.flatnonzero(stuck & (head | np.r_[False, f[:-1]]))
    b_close = np.flatnonzero(stuck & (tail | np.r_[f[1:], False]))
    blocked = list(zip(order[b_open].tolist(), (order[b_close] + 1).tolist()))
    label_out, path_out = np.empty_like(label), np.empty_like(path)
    label_out[order], path_out[order] = label, path
    return label_out, path_out, arcs, blocked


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
    T = samples.targets.shape[0]
    if by_path:
        free_comp, counts, blocked = _path_arcs(samples, free, T)
    else:
        free_comp, counts, blocked = _graph_arcs(samples, free, T, space, link)
    samples.free, samples.clearance, samples.free_component = free, clearance, free_comp
    samples.settings.update(free_components_per_target=counts, blocked=blocked, collision_margin=margin)
    return samples


def _keys(samples: ManifoldSamples) -> Tensor:
    """``(N,)`` one key per (target, component), increasing with both."""
    return samples.task_index * (int(samples.component.max()) + 1 if len(samples) else 1) + samples.component


def _path_arcs(samples: ManifoldSamples, free: Tensor, T: int) -> tuple[Tensor, Tensor, list]:
    """``free_component (N,)``, ``counts (T,)`` and ``blocked`` of 1-D components laid out as paths
    (:func:`label_paths`, on the CPU: a few small integer arrays)."""
    dev = samples.q.device
    task, comp = samples.task_index.cpu().numpy(), samples.component.cpu().numpy()
    closed = samples.settings.get("closed")
    row_closed = np.zeros(len(samples), dtype=bool) if closed is None else closed.cpu().numpy()[task]
    label, path, arcs, runs = label_paths(_keys(samples).cpu().numpy(), free.cpu().numpy(), row_closed)
    owner = np.zeros(arcs.shape[0], dtype=np.int64)
    owner[path] = task  # paths are ordered by target, then component: number the arcs per target
    before = np.cumsum(arcs) - arcs
    first = np.r_[True, owner[1:] != owner[:-1]]
    offset = before - before[np.flatnonzero(first)][np.cumsum(first) - 1]
    free_comp = np.where(label >= 0, label + offset[path], -1)
    counts = np.bincount(owner, weights=arcs, minlength=T).astype(np.int64)
    blocked = [(int(task[a]), int(comp[a]), a, b) for a, b in runs]
    return (torch.from_numpy(free_comp).to(device=dev, dtype=samples.component.dtype),
            torch.from_numpy(counts).to(dev), blocked)


def _graph_arcs(samples: ManifoldSamples, free: Tensor, T: int, space: JointSpace, link: float | None
                ) -> tuple[Tensor, Tensor, list]:
    """``free_component (N,)``, ``counts (T,)`` and no blocked runs of k-D components (the ``link`` graph)."""
    free_comp = torch.full_like(samples.component, -1)
    counts = torch.zeros(T, dtype=torch.long, device=samples.q.device)
    link = 1.5 * float(samples.settings.get("step", 0.5)) if link is None else float(link)
    keys = _keys(samples)
    for key in torch.unique(keys).tolist():
        rows = (keys == key).nonzero().reshape(-1)
        t = int(samples.task_index[rows[0]])
        label = torch.full((rows.numel(),), -1, dtype=torch.long, device=rows.device)
        fr = free[rows]
        if bool(fr.any()):
            label[fr] = _graph_components(samples.q[rows][fr], link, space)
        free_comp[rows] = torch.where(label >= 0, label + counts[t], label)
        counts[t] += int(label.max()) + 1 if bool((label >= 0).any()) else 0
    return free_comp, counts, []


CollisionCheck = Callable[[Tensor], Tensor]
