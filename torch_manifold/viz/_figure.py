"""Figure plumbing shared by the plotting modules: headless-safe figures and saving.

Figures are built with :class:`matplotlib.figure.Figure` directly (not through ``pyplot``), so
library code never opens a window, never needs a display and never leaks figures into pyplot's
global state. In a notebook, ``display(fig)`` (or ending a cell with ``fig``) shows them; in a
script, ``save="out.png"`` writes a PNG. Passing ``ax=`` draws into an axes you created yourself
(for instance with ``pyplot``), which is how to compose figures or show them interactively.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from ..errors import ManifoldError

Tensor = torch.Tensor


def _require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "torch_manifold.viz needs matplotlib: pip install 'torch-manifold[viz]'"
        ) from exc


def new_figure(ncols: int = 1, nrows: int = 1, three_d: bool = True, size: float = 4.2,
               width: float | None = None, height: float | None = None):
    """A fresh ``Figure`` with ``nrows * ncols`` axes (3-D when ``three_d``) and the axes list."""
    _require_matplotlib()
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width or size * ncols, height or size * nrows), layout="constrained")
    kw = {"projection": "3d"} if three_d else {}
    axes = [fig.add_subplot(nrows, ncols, i + 1, **kw) for i in range(nrows * ncols)]
    return fig, axes


def figure_and_axes(ax: Any = None, three_d: bool = True, size: float = 5.0):
    """Return ``(fig, ax)``: the axes given (and its figure) or a new single-axes figure."""
    if ax is not None:
        if three_d and getattr(ax, "name", "") != "3d":
            raise ManifoldError("this plot needs a 3-D axes: create it with projection='3d'")
        return ax.figure, ax
    fig, axes = new_figure(1, 1, three_d=three_d, size=size)
    return fig, axes[0]


def finish(fig, save: str | Path | None = None, dpi: int = 130):
    """Save ``fig`` as an image when ``save`` names a file (parent folders are created); return it."""
    if save is not None:
        path = Path(save)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=dpi)
    return fig


def to_numpy(x: Tensor | Any):
    """Detached CPU float64 numpy copy of a tensor (or ``np.asarray`` of anything else)."""
    import numpy as np

    if isinstance(x, torch.Tensor):
        return x.detach().to("cpu", torch.float64).numpy()
    return np.asarray(x, dtype=float)


def joint_labels(joints: tuple[int, ...]) -> list[str]:
    """Axis labels ``q1 .. qn`` (1-based, as in the paper) for the chosen joints."""
    return [f"$q_{{{j + 1}}}$" for j in joints]


def style_joint_axes(ax, joints: tuple[int, ...], limits: list[tuple[float, float]] | None = None) -> None:
    """Label the axes with joint names and set their limits (default ``[-pi, pi]``)."""
    labels = joint_labels(joints)
    default = limits is None
    limits = limits or [(-math.pi, math.pi)] * len(joints)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    if len(joints) == 3:
        ax.set_zlabel(labels[2], labelpad=-1)
        ax.set_zlim(*limits[2])
        ax.set_box_aspect(None, zoom=0.86)  # keep the z label inside the figure
    if default:
        ticks = [-3, 0, 3]
        ax.set_xticks(ticks)
        ax.set_yticks(ticks)
        if len(joints) == 3:
            ax.set_zticks(ticks)
