"""Small synthetic manifolds with known geometry for the GP tests."""
from __future__ import annotations

import math

import torch

F64 = torch.float64


def line_samples(lengthscale: float, half_length: float = 10.0, n: int = 3) -> torch.Tensor:
    """Samples on the x-axis of R^n at spacing ``lengthscale``, ``|x| <= half_length * l``: ``(M, n)``."""
    t = torch.arange(-half_length, half_length + 1e-9, 1.0, dtype=F64) * lengthscale
    X = torch.zeros(t.numel(), n, dtype=F64)
    X[:, 0] = t
    return X


def helix_samples(count: int = 40) -> torch.Tensor:
    """A smooth curved 1-D manifold in R^3: ``(count, 3)``."""
    t = torch.linspace(0.0, 4.0, count, dtype=F64)
    return torch.stack((torch.cos(t), torch.sin(t), 0.3 * t), -1)


def surface_samples(count_per_side: int = 30, spacing: float = 0.2) -> torch.Tensor:
    """A curved 2-D manifold in R^5 on a grid of parameter spacing ``spacing``: ``(count^2, 5)``."""
    u = torch.arange(count_per_side, dtype=F64) * spacing
    uu, vv = torch.meshgrid(u, u, indexing="ij")
    uu, vv = uu.reshape(-1), vv.reshape(-1)
    return torch.stack((uu, vv, 0.4 * torch.sin(uu), 0.4 * torch.cos(vv), 0.2 * torch.sin(uu + vv)), -1)


def seam_samples(spacing: float = 0.25, offset: float = 0.3) -> torch.Tensor:
    """Closed loop ``q = (t, offset)`` over the whole circle of joint 0, wrapped to [-pi, pi): ``(M, 2)``."""
    count = int(round(2 * math.pi / spacing))
    t = torch.arange(count, dtype=F64) * (2 * math.pi / count) + 0.05
    t = torch.remainder(t + math.pi, 2 * math.pi) - math.pi
    return torch.stack((t, torch.full_like(t, offset)), -1)
