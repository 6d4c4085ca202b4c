"""Tool-axis alignment error (the ``axis`` and ``position+axis`` kinds of ``ChainTask``), batched in torch.

The error of a unit tool axis ``a`` against a unit direction ``d`` is the rotation vector of the
shortest rotation from ``d`` to ``a``, ``w = angle(d, a) (d x a) / |d x a|``, which is perpendicular to
``d``; the residual is its two coordinates in a fixed orthonormal basis ``(b1, b2)`` of the plane
perpendicular to ``d`` (``b1 = normalize(h x d)`` with ``h`` the world x axis, or y when ``d`` is
close to x; ``b2 = d x b1``). Its norm is the angle between ``a`` and ``d``.
"""
from __future__ import annotations

import math

import torch

Tensor = torch.Tensor

_SMALL = 1e-4  # angle below which the series of phi / sin(phi) and its derivative are used


def perpendicular_basis(d: Tensor) -> Tensor:
    """Orthonormal rows ``(b1, b2)`` spanning the plane perpendicular to unit ``d: (B, 3)`` -> ``(B, 2, 3)``."""
    use_y = d[:, :1].abs() > 0.9
    helper = torch.cat((~use_y, use_y, torch.zeros_like(use_y)), -1).to(d.dtype)
    b1 = torch.linalg.cross(helper, d)
    b1 = b1 / b1.norm(dim=-1, keepdim=True)
    return torch.stack((b1, torch.linalg.cross(d, b1)), -2)


def axis_alignment_error(a: Tensor, d: Tensor, da: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
    """Axis-alignment residual ``(B, 2)`` of unit axes ``a`` against unit directions ``d`` (both ``(B, 3)``).

    ``da: (B, 3, n)`` is ``d a / d q``; returns the residual and, when ``da`` is given, its
    Jacobian ``(B, 2, n)``. At ``a = -d`` exactly the angle is ``pi`` along ``b1`` (every
    perpendicular axis is a shortest rotation there, and the gradient is not defined).
    """
    basis = perpendicular_basis(d)
    cross = torch.linalg.cross(d, a)
    s = cross.norm(dim=-1, keepdim=True)
    c = (d * a).sum(-1, keepdim=True)
    phi = torch.atan2(s, c)
    small = phi < _SMALL
    s_safe = torch.where(small, torch.ones_like(s), s).clamp_min(1e-300)
    g = torch.where(small, 1 + phi * phi / 6, phi / s_safe)  # phi / sin(phi)
    w = g * cross
    antipodal = (s < 1e-12) & (c < 0)
    w = torch.where(antipodal, math.pi * basis[:, 0], w)
    r = (basis @ w.unsqueeze(-1)).squeeze(-1)
    if da is None:
        return r, None
    # dg/dc with c = cos(phi): -(sin phi - phi cos phi) / sin^3 phi  (-> -1/3 - 2 phi^2 / 15 at 0)
    dg = torch.where(small, -(1.0 / 3 + 2 * phi * phi / 15), -(s - phi * c) / s_safe**3)
    dcross = torch.linalg.cross(d.unsqueeze(-1).expand_as(da), da, dim=-2)  # (B, 3, n)
    dc = (d.unsqueeze(-1) * da).sum(-2, keepdim=True)  # (B, 1, n)
    dw = g.unsqueeze(-1) * dcross + cross.unsqueeze(-1) * (dg.unsqueeze(-1) * dc)
    return r, basis @ dw
