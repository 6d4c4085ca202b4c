"""Implicit fields drawn in joint space: slices, the max-marginal view, level sets, distances.

A *field* is anything the library's projection accepts: an object with ``n`` and ``query(q)``
(like :class:`torch_manifold.gp.ManifoldGP`), or more loosely any callable ``phi(q): (B, n) -> (B,)``
with an optional ``distance(q)`` method.

For ``n > 3`` the paper shows three chosen joints and "marginalizes the remaining dimensions by
taking the maximum": at each grid point ``g`` of the chosen joints we evaluate the field at
``[g, o_k]`` for a set of candidate values ``o_k`` of the other joints and keep the largest
``phi`` (the smallest distance). Good candidates are the other-joint coordinates of the manifold
samples themselves (``others=samples.q``), optionally mixed with random ones (``n_random``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ManifoldError
from ._figure import figure_and_axes, finish, new_figure, style_joint_axes, to_numpy
from .joint_space import check_joints, configurations

Tensor = torch.Tensor

QUANTITIES = ("phi", "distance")


@dataclass
class FieldGrid:
    """Field values on a regular grid over 2 or 3 chosen joints.

    Attributes:
        joints: the chosen joint indices ``(k,)``.
        axes: ``k`` tensors ``(R_i,)`` of grid coordinates.
        phi: ``(R_1, ..., R_k)`` max-marginal field values (``None`` if not computed).
        distance: ``(R_1, ..., R_k)`` min-marginal distances (``None`` if not computed).
        n_candidates: how many values of the other joints each grid point was maximised over.
    """

    joints: tuple[int, ...]
    axes: list[Tensor]
    phi: Tensor | None
    distance: Tensor | None
    n_candidates: int

    @property
    def points(self) -> Tensor:
        """Grid points ``(G, k)`` in the chosen joints, in the order of ``values.reshape(-1)``."""
        mesh = torch.meshgrid(*self.axes, indexing="ij")
        return torch.stack([m.reshape(-1) for m in mesh], -1)

    def values(self, quantity: str) -> Tensor:
        """The grid of ``quantity`` (``"phi"`` or ``"distance"``), raising if it was not computed."""
        if quantity not in QUANTITIES:
            raise ManifoldError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
        v = getattr(self, quantity)
        if v is None:
            raise ManifoldError(f"this FieldGrid was computed without {quantity!r}")
        return v

    @property
    def limits(self) -> list[tuple[float, float]]:
        return [(float(a[0]), float(a[-1])) for a in self.axes]


def _field_dim(field: Any, others: Tensor | None, fixed: Tensor | None) -> int:
    n = getattr(field, "n", None)
    if n is None and others is not None:
        n = others.shape[-1]
    if n is None and fixed is not None:
        n = fixed.shape[-1]
    if n is None:
        raise ManifoldError("cannot tell the configuration dimension: give the field an `n` or pass others=/fixed=")
    return int(n)


def _field_dtype(field: Any) -> tuple[torch.dtype, torch.device]:
    if isinstance(field, torch.nn.Module):
        for t in list(field.buffers()) + list(field.parameters()):
            if t.is_floating_point():
                return t.dtype, t.device
    return torch.float64, torch.device("cpu")


def evaluate_field(field: Any, q: Tensor, quantities: Sequence[str] = QUANTITIES) -> dict[str, Tensor]:
    """Evaluate ``phi`` and/or ``distance`` of a field at ``q: (B, n)`` -> dict of ``(B,)`` tensors."""
    out: dict[str, Tensor] = {}
    for name in quantities:
        if name not in QUANTITIES:
            raise ManifoldError(f"quantity must be one of {QUANTITIES}, got {name!r}")
    with torch.no_grad():
        if "phi" in quantities and "distance" in quantities and hasattr(field, "query"):
            res = field.query(q)  # one kernel pass for both
            return {"phi": res.phi.reshape(-1), "distance": res.distance.reshape(-1)}
        if "phi" in quantities:
            out["phi"] = field(q).reshape(-1)
        if "distance" in quantities:
            if hasattr(field, "distance"):
                out["distance"] = field.distance(q).reshape(-1)
            elif hasattr(field, "query"):
                out["distance"] = field.query(q).distance.reshape(-1)
            else:
                raise ManifoldError("this field has no distance(q); plot quantity='phi' instead")
    return out


def field_grid(
    field: Any,
    joints: Sequence[int] = (0, 1, 2),
    resolution: int = 32,
    limits: Sequence[tuple[float, float]] | None = None,
    others: Any = None,
    n_random: int = 0,
    fixed: Tensor | None = None,
    quantities: Sequence[str] = QUANTITIES,
    chunk: int = 262_144,
    generator: torch.Generator | None = None,
    max_others: int = 512,
) -> FieldGrid:
    """Field values on a grid over ``joints``, the other joints fixed or max-marginalised.

    Args:
        field: a field (``phi = field(q)``, optionally ``field.distance(q)``).
        joints: 2 or 3 joint indices to grid.
        resolution: grid points per axis.
        limits: ``(low, high)`` per chosen joint; default ``[-pi, pi]``.
        others: ``ManifoldSamples`` or ``(K, n)`` configurations whose other-joint coordinates are
            the candidates of the max-marginal (the paper's view for ``n > 3``).
        n_random: additional candidates drawn uniformly in ``[-pi, pi]`` (seed with ``generator``).
        fixed: ``(n,)`` configuration: a plain slice through it instead of a max-marginal.
        quantities: which of ``"phi"``, ``"distance"`` to compute.
        chunk: largest number of field evaluations per call (bounds memory).
        max_others: at most this many rows of ``others`` are used (an even stride through them):
            the cost is ``resolution**k * candidates`` field evaluations.

    Returns:
        :class:`FieldGrid`; ``phi`` is the max over candidates, ``distance`` the min.
    """
    others_q = configurations(others) if others is not None else None
    n = _field_dim(field, others_q, fixed)
    joints = check_joints(joints, n)
    k = len(joints)
    if int(resolution) < 2:
        raise ManifoldError(f"resolution must be >= 2, got {resolution}")
    dtype, device = _field_dtype(field)
    limits = list(limits) if limits is not None else [(-math.pi, math.pi)] * k
    if len(limits) != k:
        raise ManifoldError(f"limits must give one (low, high) pair per chosen joint ({k}), got {len(limits)}")
    axes = [torch.linspace(float(lo), float(hi), int(resolution), dtype=dtype, device=device) for lo, hi in limits]
    rest = [j for j in range(n) if j not in joints]

    if not rest:
        cands = torch.zeros(1, 0, dtype=dtype, device=device)
    elif fixed is not None:
        fixed = torch.as_tensor(fixed, dtype=dtype, device=device).reshape(-1)
        if fixed.shape[0] != n:
            raise ManifoldError(f"fixed must be a ({n},) configuration, got {tuple(fixed.shape)}")
        cands = fixed[rest].unsqueeze(0)
    else:
        parts = []
        if others_q is not None:
            if others_q.shape[1] != n:
                raise ManifoldError(f"others must have {n} columns, got {others_q.shape[1]}")
            stride = max(1, math.ceil(others_q.shape[0] / int(max_others)))
            parts.append(others_q.to(device, dtype)[::stride, rest])
        if n_random > 0:
            u = torch.rand(int(n_random), len(rest), generator=generator, dtype=torch.float64)
            parts.append((u * 2 * math.pi - math.pi).to(device, dtype))
        if not parts:
            raise ManifoldError(
                f"the field has {n} joints and only {k} are plotted: pass others= (e.g. the samples), "
                "n_random= or fixed= to say what the other joints are"
            )
        cands = torch.cat(parts, 0)

    grid = torch.stack([m.reshape(-1) for m in torch.meshgrid(*axes, indexing="ij")], -1)  # (G, k)
    G, K = grid.shape[0], cands.shape[0]
    per_chunk = max(1, int(chunk) // K)
    results: dict[str, list[Tensor]] = {name: [] for name in quantities}
    for start in range(0, G, per_chunk):
        g = grid[start:start + per_chunk]
        q = torch.empty(g.shape[0], K, n, dtype=dtype, device=device)
        q[:, :, list(joints)] = g.unsqueeze(1)
        if rest:
            q[:, :, rest] = cands.unsqueeze(0)
        vals = evaluate_field(field, q.reshape(-1, n), quantities)
        for name, v in vals.items():
            v = v.reshape(g.shape[0], K)
            results[name].append(v.amax(1) if name == "phi" else v.amin(1))
    shape = tuple(int(resolution) for _ in range(k))
    out = {name: torch.cat(v).reshape(shape).cpu() for name, v in results.items()}
    return FieldGrid(joints, [a.cpu() for a in axes], out.get("phi"), out.get("distance"), K)


def _as_paths(paths: Any) -> list[Tensor]:
    if paths is None:
        return []
    if isinstance(paths, torch.Tensor):
        if paths.dim() == 2:
            return [paths]
        if paths.dim() == 3:
            return list(paths)
        raise ManifoldError(f"paths must be (T, n), (B, T, n) or a list of (T, n), got {tuple(paths.shape)}")
    return [torch.as_tensor(p) for p in paths]


def draw_paths(ax: Any, paths: Any, joints: Sequence[int], color: str = "red", label: str | None = "path") -> None:
    """Draw configuration-space paths ``(T, n)`` (a list, or ``(B, T, n)``) on joint axes.

    Each path is a line with a hollow circle at its start and a filled dot at its end.
    """
    for i, p in enumerate(_as_paths(paths)):
        if p.dim() != 2:
            raise ManifoldError(f"each path must be (T, n), got {tuple(p.shape)}")
        pts = to_numpy(p[:, list(joints)])
        ax.plot(*pts.T, color=color, linewidth=1.6, label=label if i == 0 else None)
        ax.scatter(*pts[:1].T, s=22, facecolors="white", edgecolors=color, linewidths=1.2, zorder=5)
        ax.scatter(*pts[-1:].T, s=22, color=color, zorder=5)


def _grid_of(field_or_grid: Any, joints, quantity: str, grid_kw: dict) -> FieldGrid:
    if isinstance(field_or_grid, FieldGrid):
        return field_or_grid
    return field_grid(field_or_grid, joints, quantities=(quantity,), **grid_kw)


def plot_field(
    field: Any,
    joints: Sequence[int] = (0, 1, 2),
    quantity: str = "phi",
    show_range: tuple[float, float] | None = None,
    samples: Any = None,
    paths: Any = None,
    ax: Any = None,
    title: str | None = None,
    cmap: str | None = None,
    point_size: float = 4.0,
    max_points: int = 25_000,
    save: str | Path | None = None,
    **grid_kw: Any,
):
    """Draw ``phi`` or the distance over 2 joints (image + contours) or 3 joints (coloured points).

    Args:
        field: a field, or a precomputed :class:`FieldGrid` (then ``joints``/``grid_kw`` are unused).
        quantity: ``"phi"`` (the manifold field, paper Fig. 4a) or ``"distance"`` (Fig. 4c).
        show_range: in 3-D only grid points with a value in this range are drawn (default
            ``phi >= 0.3`` or ``distance <= 25 %`` of its largest value) so the inside stays visible.
        samples: configurations to overlay (black dots).
        paths: configuration-space paths to overlay (red lines), e.g. projections to the manifold.
        max_points: in 3-D at most this many grid points are drawn (an even stride through the
            selected ones) so fine grids stay quick to render.
        grid_kw: passed to :func:`field_grid` (``resolution``, ``others``, ``n_random``, ``fixed``...).
    """
    grid = _grid_of(field, joints, quantity, grid_kw)
    vals = grid.values(quantity)
    joints = grid.joints
    cmap = cmap or ("viridis" if quantity == "phi" else "inferno")
    label = r"$\phi(q)$" if quantity == "phi" else r"distance $d(q)$"
    three_d = len(joints) == 3
    fig, ax = figure_and_axes(ax, three_d=three_d)
    v = to_numpy(vals)
    if three_d:
        pts = to_numpy(grid.points)
        flat = v.reshape(-1)
        if show_range is None:
            show_range = (0.3, math.inf) if quantity == "phi" else (-math.inf, 0.25 * float(flat.max()))
        sel = (flat >= show_range[0]) & (flat <= show_range[1])
        idx = np.flatnonzero(sel)
        if idx.size > max_points:
            sel = np.zeros_like(sel)
            sel[idx[:: int(np.ceil(idx.size / max_points))]] = True
        vals = flat[sel]
        lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (0.0, 1.0)
        # opacity grows towards the manifold so the core shows through the outer shell
        near = (vals - lo) / (hi - lo + 1e-12) if quantity == "phi" else (hi - vals) / (hi - lo + 1e-12)
        scale = min(1.0, (4000.0 / max(vals.size, 1)) ** 0.5)  # denser clouds get more transparent
        alphas = np.clip((0.03 + 0.6 * near**2) * max(scale, 0.25), 0.01, 1.0)
        sc = ax.scatter(*pts[sel].T, c=vals, cmap=cmap, s=point_size, alpha=alphas, depthshade=False,
                        vmin=lo, vmax=hi)
    else:
        a0, a1 = to_numpy(grid.axes[0]), to_numpy(grid.axes[1])
        sc = ax.pcolormesh(a0, a1, v.T, cmap=cmap, shading="auto")
        levels = [0.5, 0.9, 0.995] if quantity == "phi" else None
        cs = ax.contour(a0, a1, v.T, levels=levels, colors="white", linewidths=0.7)
        ax.clabel(cs, fontsize=6)
    fig.colorbar(sc, ax=ax, shrink=0.6, label=label)
    if samples is not None:
        s = to_numpy(configurations(samples)[:, list(joints)])
        kw = dict(depthshade=False) if three_d else {}
        ax.scatter(*s.T, s=9, color="black", label="samples", **kw)
    draw_paths(ax, paths, joints)
    style_joint_axes(ax, joints, grid.limits)
    if title:
        ax.set_title(title)
    if samples is not None or paths is not None:
        ax.legend(loc="upper left", fontsize=7)
    return finish(fig, save)


def plot_distance_field(field: Any, joints: Sequence[int] = (0, 1, 2), paths: Any = None, **kw: Any):
    """The pseudo-distance field with optional paths to the manifold drawn on it (paper Fig. 4c/7)."""
    return plot_field(field, joints, quantity="distance", paths=paths, **kw)


def plot_level_set(
    field: Any,
    joints: Sequence[int] = (0, 1, 2),
    threshold: float = 0.995,
    samples: Any = None,
    paths: Any = None,
    ax: Any = None,
    title: str | None = None,
    color: str = "tab:blue",
    point_size: float = 6.0,
    save: str | Path | None = None,
    **grid_kw: Any,
):
    """Grid points with ``phi > threshold``: the reconstructed manifold (paper Fig. 4b, 0.995).

    A thin level set needs a fine grid; raise ``resolution`` (or lower ``threshold``) if few points
    pass. Raises ``ValueError`` when none does, instead of drawing an empty picture.
    """
    grid = _grid_of(field, joints, "phi", grid_kw)
    joints = grid.joints
    phi = grid.values("phi").reshape(-1)
    sel = phi > float(threshold)
    if not bool(sel.any()):
        raise ManifoldError(
            f"no grid point has phi > {threshold} (max {float(phi.max()):.4f}): "
            "use a finer resolution or a lower threshold"
        )
    three_d = len(joints) == 3
    fig, ax = figure_and_axes(ax, three_d=three_d)
    pts = to_numpy(grid.points[sel])
    kw = dict(depthshade=True) if three_d else {}
    ax.scatter(*pts.T, s=point_size, color=color, alpha=0.8, label=rf"$\phi > {threshold}$", **kw)
    if samples is not None:
        s = to_numpy(configurations(samples)[:, list(joints)])
        kw2 = dict(depthshade=False) if three_d else {}
        ax.scatter(*s.T, s=12, color="black", marker="x", label="samples", **kw2)
    draw_paths(ax, paths, joints)
    style_joint_axes(ax, joints, grid.limits)
    ax.legend(loc="upper left", fontsize=7)
    if title:
        ax.set_title(title)
    return finish(fig, save)


def plot_manifold_fields(
    field: Any,
    joints: Sequence[int] = (0, 1, 2),
    threshold: float = 0.995,
    samples: Any = None,
    paths: Any = None,
    titles: Sequence[str] = ("(a) manifold field", "(b) null-space manifold", "(c) distance field"),
    save: str | Path | None = None,
    **grid_kw: Any,
):
    """The paper's three-panel view (Fig. 4 / Fig. 7 a-c): ``phi``, its level set, the distance.

    One grid evaluation serves all three panels. ``paths`` (red) are drawn on every panel;
    ``samples`` on the level-set panel. ``grid_kw`` as in :func:`field_grid`.
    """
    grid = field if isinstance(field, FieldGrid) else field_grid(field, joints, quantities=QUANTITIES, **grid_kw)
    three_d = len(grid.joints) == 3
    fig, axes = new_figure(3, 1, three_d=three_d, size=4.4)
    plot_field(grid, quantity="phi", paths=paths, ax=axes[0], title=titles[0])
    plot_level_set(grid, threshold=threshold, samples=samples, paths=paths, ax=axes[1], title=titles[1])
    plot_field(grid, quantity="distance", paths=paths, ax=axes[2], title=titles[2])
    return finish(fig, save)
