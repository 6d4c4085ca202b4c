"""Sampled manifolds drawn in joint space: 3-D scatters and method comparisons (paper Fig. 3, 9)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ._figure import figure_and_axes, finish, new_figure, style_joint_axes, to_numpy

Tensor = torch.Tensor

_MARKERS = ("o", "^", "s", "D", "v", "P", "X")
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")


def configurations(samples: Any) -> Tensor:
    """``(N, n)`` configurations from a ``ManifoldSamples`` (its ``.q``) or a tensor."""
    q = getattr(samples, "q", samples)
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"expected ManifoldSamples or a (N, n) tensor, got {type(samples).__name__}")
    if q.dim() != 2 or q.shape[0] == 0:
        raise ManifoldError(f"configurations must have shape (N, n) with N >= 1, got {tuple(q.shape)}")
    if not bool(torch.isfinite(q).all()):
        raise ManifoldError("configurations contain NaN or inf")
    return q


def pick_joints(q: Tensor, k: int = 3) -> tuple[int, ...]:
    """The ``k`` joints along which ``q: (N, n)`` spreads most (circular spread for angles).

    Used as the default view when ``n > 3``: the redundant motion shows up on these joints.
    """
    n = q.shape[-1]
    if n <= k:
        return tuple(range(n))
    # 1 - |mean(exp(i q))| is the circular variance: robust to wrap-around at +-pi
    spread = 1.0 - torch.sqrt(torch.cos(q).mean(0) ** 2 + torch.sin(q).mean(0) ** 2)
    top = torch.topk(spread, k).indices.sort().values
    return tuple(int(j) for j in top)


def order_along_curve(q: Tensor) -> Tensor:
    """Indices ``(N,)`` that walk the samples ``q: (N, n)`` of a 1-D manifold piece end to end.

    Greedy nearest-neighbour chain starting at the sample farthest from the centroid (an end of an
    open curve). Samplers may store the two walking directions one after the other; this order
    makes a colour sweep or a pose sequence follow the self-motion. ``O(N^2)`` memory: meant for
    the few hundred samples one draws.
    """
    q = configurations(q)
    N = q.shape[0]
    D = torch.cdist(q, q)
    start = int((q - q.mean(0)).norm(dim=-1).argmax())
    order = [start]
    used = torch.zeros(N, dtype=torch.bool)
    used[start] = True
    for _ in range(N - 1):
        d = D[order[-1]].masked_fill(used, float("inf"))
        nxt = int(d.argmin())
        order.append(nxt)
        used[nxt] = True
    return torch.tensor(order, dtype=torch.long)


def check_joints(joints: Sequence[int] | None, n: int, q: Tensor | None = None, k: int = 3) -> tuple[int, ...]:
    """Validate a choice of 2 or 3 distinct joint indices in ``[0, n)`` (default: :func:`pick_joints`)."""
    if joints is None:
        if n < 2:
            raise ManifoldError("joint-space plots need at least 2 joints")
        return pick_joints(q, k) if q is not None else tuple(range(min(n, k)))
    joints = tuple(int(j) for j in joints)
    if len(joints) not in (2, 3) or len(set(joints)) != len(joints):
        raise ManifoldError(f"joints must be 2 or 3 distinct indices, got {joints}")
    if any(j < 0 or j >= n for j in joints):
        raise ManifoldError(f"joint indices must lie in [0, {n}), got {joints}")
    return joints


def _color_values(samples: Any, color_by: Any, N: int):
    """Return ``(values or None, label, categorical)`` for the chosen colouring."""
    if color_by is None:
        return None, None, False
    if isinstance(color_by, str):
        if color_by == "residual":
            vals = getattr(samples, "residual_norm", None)
            label, categorical = "residual norm", False
        elif color_by in ("component", "task_index"):
            vals = getattr(samples, color_by, None)
            label, categorical = color_by.replace("_", " "), color_by == "component"
        else:
            raise ManifoldError(f"color_by must be 'component', 'task_index', 'residual', a tensor or None, "
                                f"got {color_by!r}")
        if vals is None:
            return None, None, False  # plain tensors carry no labels: draw in one colour
        return to_numpy(vals), label, categorical
    vals = to_numpy(color_by).reshape(-1)
    if vals.shape[0] != N:
        raise ManifoldError(f"color_by has {vals.shape[0]} values for {N} configurations")
    return vals, "task parameter", False


def plot_samples(
    samples: Any,
    joints: Sequence[int] | None = None,
    color_by: Any = "component",
    ax: Any = None,
    title: str | None = None,
    limits: list[tuple[float, float]] | None = None,
    size: float = 10.0,
    cmap: str = "viridis",
    colorbar: bool = True,
    color_label: str | None = None,
    save: str | Path | None = None,
    **scatter_kw: Any,
):
    """Scatter sampled configurations in three (or two) chosen joints.

    Args:
        samples: ``ManifoldSamples`` or ``(N, n)`` tensor.
        joints: 2 or 3 joint indices (0-based); default the 3 joints with the largest spread.
        color_by: ``"component"`` (connected pieces of the manifold), ``"task_index"`` (which
            target of a task family), ``"residual"``, an ``(N,)`` tensor of any task parameter
            (e.g. the x position along a line task), or ``None`` for one colour.
        ax: existing axes to draw into (3-D for three joints).
        limits: axis limits per chosen joint; default ``[-pi, pi]``.
        color_label: colour-bar label (default from ``color_by``).
        save: write the figure to this image file.

    Returns:
        the matplotlib ``Figure``.
    """
    q = configurations(samples)
    joints = check_joints(joints, q.shape[1], q)
    fig, ax = figure_and_axes(ax, three_d=len(joints) == 3)
    pts = to_numpy(q[:, list(joints)])
    vals, label, categorical = _color_values(samples, color_by, q.shape[0])
    kw: dict[str, Any] = dict(s=size, depthshade=False) if len(joints) == 3 else dict(s=size)
    kw.update(scatter_kw)
    if vals is None:
        kw.setdefault("color", "tab:blue")
        ax.scatter(*pts.T, **kw)
    elif categorical:
        import numpy as np

        for c in np.unique(vals):
            sel = vals == c
            ax.scatter(*pts[sel].T, color=_COLORS[int(c) % len(_COLORS)], label=f"component {int(c)}", **kw)
        if len(np.unique(vals)) > 1:
            ax.legend(loc="upper left", fontsize=8)
    else:
        sc = ax.scatter(*pts.T, c=vals, cmap=cmap, **kw)
        if colorbar:
            fig.colorbar(sc, ax=ax, shrink=0.6, label=color_label or label)
    style_joint_axes(ax, joints, limits)
    if title:
        ax.set_title(title)
    return finish(fig, save)


def plot_sampling_comparison(
    panels: Mapping[str, Any] | Sequence[Mapping[str, Any]],
    joints: Sequence[int] | None = None,
    titles: Sequence[str] | None = None,
    reference: Tensor | None = None,
    size: float = 14.0,
    save: str | Path | None = None,
):
    """Overlay the samples of several methods, one 3-D panel per mapping (paper Fig. 3).

    Args:
        panels: ``{"Newton": samples, "Zigzag": samples, "Random IK": samples}``, or a list of
            such mappings (e.g. fine and coarse settings side by side).
        joints: joints to show (default: the spread-based choice on the first panel).
        titles: one title per panel.
        reference: optional ``(M, n)`` dense points of the true manifold drawn as a thin grey line.
        save: write the figure to this image file.
    """
    if isinstance(panels, Mapping):
        panels = [panels]
    panels = list(panels)
    if not panels or any(not p for p in panels):
        raise ManifoldError("plot_sampling_comparison needs at least one non-empty {method: samples} mapping")
    if titles is not None and len(titles) != len(panels):
        raise ManifoldError(f"got {len(titles)} titles for {len(panels)} panels")
    first = configurations(next(iter(panels[0].values())))
    joints = check_joints(joints, first.shape[1], first)
    three_d = len(joints) == 3
    fig, axes = new_figure(len(panels), 1, three_d=three_d, size=4.6)
    for i, (ax, panel) in enumerate(zip(axes, panels)):
        if reference is not None:
            ref = to_numpy(configurations(reference)[:, list(joints)])
            ax.plot(*ref.T, ".", color="0.75", markersize=1.0, label="true manifold")
        for k, (name, samples) in enumerate(panel.items()):
            q = configurations(samples)
            if q.shape[1] != first.shape[1]:
                raise ManifoldError(f"method {name!r} has {q.shape[1]} joints, expected {first.shape[1]}")
            pts = to_numpy(q[:, list(joints)])
            kw = dict(depthshade=False) if three_d else {}
            ax.scatter(*pts.T, s=size, marker=_MARKERS[k % len(_MARKERS)], color=_COLORS[k % len(_COLORS)],
                       label=f"{name} (N={q.shape[0]})", alpha=0.85, **kw)
        style_joint_axes(ax, joints)
        ax.legend(loc="upper left", fontsize=7)
        if titles is not None:
            ax.set_title(titles[i])
    return finish(fig, save)
