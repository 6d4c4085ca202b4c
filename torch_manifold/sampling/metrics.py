"""Sampling quality metrics: the paper's coverage volume."""
from __future__ import annotations

import math

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..validation import check_finite, check_positive
from .samples import ManifoldSamples

Tensor = torch.Tensor


def coverage_volume(
    samples: ManifoldSamples | Tensor,
    spacing: float = 0.05,
    eps: float = 0.5,
    task=None,
    lower: Tensor | None = None,
    upper: Tensor | None = None,
    periodic: Tensor | None = None,
    max_offsets: int = 5_000_000,
    chunk: int = 1 << 22,
    dense_limit: int = 1 << 25,
) -> float:
    """Volume of configuration space covered by the ``eps``-neighbourhoods of the samples.

    The paper's definition: lay a uniform grid of spacing ``s`` over the configuration space,
    count the grid points within ``eps`` of at least one sample and multiply by the cell volume.
    Only grid points near the samples are visited (each sample enumerates the grid points of its
    own ``eps``-ball), in chunks, so memory is ``O(chunk)`` whatever the box size.

    The box is ``[lower, upper]`` (default: the task's joint limits, else ``[-pi, pi]``). On
    periodic joints (default: the task's, else all) the grid wraps: the spacing is adjusted to
    ``(upper - lower) / round((upper - lower) / s)`` so the grid closes exactly and neighbourhoods
    that cross ``+-pi`` count once. On other joints grid points outside the box are dropped.

    Note: the paper states ``s = 0.05, eps = 0.5`` for Table I, but its numbers equal
    ``N * 4/3 pi 0.05^3`` (disjoint balls of radius 0.05), i.e. they match ``eps = 0.05``.

    Args:
        samples: :class:`ManifoldSamples` or ``q: (N, n)``.
        spacing: grid spacing ``s``.
        eps: neighbourhood radius.
        max_offsets: refuse (``ValueError``) if one ball holds more grid points than this
            (high dimension with a fine grid); coarsen ``spacing`` then.
        chunk: pairwise entries processed at once.
        dense_limit: grids with at most this many points are counted with a bitmap, larger
            ones with ``torch.unique`` on the visited indices.

    Returns:
        The covered volume in ``rad^n`` (python float).
    """
    q = samples.q if isinstance(samples, ManifoldSamples) else samples
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"samples must be ManifoldSamples or a (N, n) tensor, got {type(q).__name__}")
    if q.dim() != 2:
        raise ManifoldError(f"samples must have shape (N, n), got {tuple(q.shape)}")
    check_finite(q, "samples")
    s = check_positive(spacing, "spacing")
    e = check_positive(eps, "eps")
    N, n = q.shape
    q = q.detach().to(torch.float64).cpu()
    if task is not None:
        lower = task.lower if lower is None else lower
        upper = task.upper if upper is None else upper
        periodic = task.periodic if periodic is None else periodic
    f64 = torch.float64
    lo = torch.full((n,), -math.pi, dtype=f64) if lower is None else torch.as_tensor(lower, dtype=f64).cpu()
    hi = torch.full((n,), math.pi, dtype=f64) if upper is None else torch.as_tensor(upper, dtype=f64).cpu()
    per = torch.ones(n, dtype=torch.bool) if periodic is None else torch.as_tensor(periodic, dtype=torch.bool).cpu()
    if lo.shape != (n,) or hi.shape != (n,) or per.shape != (n,):
        raise ManifoldError(f"lower, upper and periodic must have shape ({n},)")
    if N == 0:
        return 0.0
    width = hi - lo
    counts = torch.where(per, torch.round(width / s), torch.floor(width / s) + 1).clamp(min=1).long()
    step = torch.where(per, width / counts, torch.full_like(width, s))

    radius = torch.ceil(e / step).long() + 1
    sizes = (2 * radius + 1).tolist()
    total = math.prod(sizes)
    if total > max_offsets:
        raise ManifoldError(
            f"an eps-ball holds about {total} grid points in {n} dimensions (spacing {s:g}, eps {e:g}); "
            f"coarsen the spacing or raise max_offsets"
        )
    axes = [torch.arange(-r, r + 1) for r in radius.tolist()]
    offsets = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    # keep only offsets that can reach the ball from anywhere inside the sample's cell
    reach = e + float(torch.linalg.vector_norm(step))
    offsets = offsets[torch.linalg.vector_norm(offsets * step, dim=-1) <= reach]
    M = offsets.shape[0]
    strides = torch.ones(n, dtype=torch.long)
    for d in range(n - 2, -1, -1):
        strides[d] = strides[d + 1] * counts[d + 1]

    q = torch.where(per, torch.remainder(q - lo, width) + lo, q)
    base = torch.floor((q - lo) / step).long()  # (N, n)
    n_grid = int(torch.prod(counts.double()))
    occupied = torch.zeros(n_grid, dtype=torch.bool) if n_grid <= dense_limit else None  # bitmap or unique
    found = []
    rows = max(1, chunk // max(1, M * n))
    for a in range(0, N, rows):
        b = min(N, a + rows)
        idx = base[a:b, None, :] + offsets[None]  # (c, M, n)
        disp = lo + idx * step - q[a:b, None, :]
        inside = (disp * disp).sum(-1) <= e * e
        wrapped = torch.where(per, torch.remainder(idx, counts), idx)
        in_box = ((wrapped >= 0) & (wrapped < counts)).all(-1)
        lin = (wrapped * strides).sum(-1)[inside & in_box]
        if occupied is not None:
            occupied[lin] = True
        else:
            found.append(torch.unique(lin))
    n_points = int(occupied.sum()) if occupied is not None else int(torch.unique(torch.cat(found)).numel())
    return n_points * float(torch.prod(step))
