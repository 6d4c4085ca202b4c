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


def central_difference(f, q: torch.Tensor, h: float = 1e-6) -> torch.Tensor:
    """Row-wise gradient ``(B, n)`` of ``f: (B, n) -> (B,)`` by central differences (independent of autograd)."""
    out = torch.empty_like(q)
    with torch.no_grad():
        for j in range(q.shape[1]):
            step = torch.zeros_like(q)
            step[:, j] = h
            out[:, j] = (f(q + step) - f(q - step)) / (2 * h)
    return out


def planar_ik(target=(0.1, -0.4), links=(0.3, 0.25, 0.2), psi: torch.Tensor | None = None, elbow: float = 1.0):
    """Exact solutions of the 3-link planar arm by closed-form IK over end-link angles ``psi``: ``(M, 3)``,
    wrapped to ``[-pi, pi)`` (rows whose wrist is out of reach are dropped)."""
    l1, l2, l3 = links
    psi = torch.linspace(-math.pi, math.pi, 64, dtype=F64) if psi is None else psi
    wrist = torch.stack((target[0] - l3 * torch.cos(psi), target[1] - l3 * torch.sin(psi)), -1)
    cos_elbow = (wrist.square().sum(-1) - l1**2 - l2**2) / (2 * l1 * l2)
    ok = cos_elbow.abs() <= 1
    psi, wrist, cos_elbow = psi[ok], wrist[ok], cos_elbow[ok]
    q2 = elbow * torch.acos(cos_elbow)
    q1 = torch.atan2(wrist[:, 1], wrist[:, 0]) - torch.atan2(l2 * torch.sin(q2), l1 + l2 * torch.cos(q2))
    q = torch.stack((q1, q2, psi - q1 - q2), -1)
    return torch.remainder(q + math.pi, 2 * math.pi) - math.pi
