"""The criterion's gradient projected onto the manifold's tangent space, joints held at a limit kept still."""
from __future__ import annotations

import torch

from ..space import JointSpace

Tensor = torch.Tensor

LIMIT_BAND = 1e-8
"""A joint within this many radians of an enforced limit counts as on it (the solver lands within round-off of a
limit, not always on it)."""


def project_to_null(J: Tensor, g: Tensor, floor: float = 1e-12) -> Tensor:
    """``g - J^T (J J^T + floor I)^{-1} J g``: the part of ``g: (B, n)`` in the null space of ``J: (B, m, n)``."""
    A = J @ J.mT
    A = A + floor * torch.eye(A.shape[-1], dtype=A.dtype, device=A.device)
    y = torch.linalg.solve(A, (J @ g[..., None]))
    return g - (J.mT @ y)[..., 0]


def tangent_gradient(J: Tensor, g: Tensor, q: Tensor, space: JointSpace) -> Tensor:
    """The ascent direction ``(B, n)`` on the manifold at ``q: (B, n)`` for a criterion gradient ``g: (B, n)``.

    The projection of ``g`` onto ``Null(J)``; where that would push a joint that sits on an enforced limit
    outwards, the joint is held (its column of ``J`` and its entry of ``g`` removed) and the rest projected again,
    so the direction slides along the limit instead of into it (the solver's clip would undo such a step); within
    ``LIMIT_BAND`` of a limit counts as on it.
    """
    u = project_to_null(J, g)
    if not space.enforces_limits:
        return u
    held = ((q <= space.lower + LIMIT_BAND) & (u < 0)) | ((q >= space.upper - LIMIT_BAND) & (u > 0))
    if not bool(held.any()):
        return u
    keep = (~held).to(J.dtype)
    return project_to_null(J * keep[:, None, :], g * keep) * keep
