"""Analytic ground truths for the sampling tests (3-link planar arm with links (0.3, 0.25, 0.2))."""
from __future__ import annotations

import math

import torch

LINKS = (0.3, 0.25, 0.2)


def wrap(x: torch.Tensor) -> torch.Tensor:
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def self_motion_loop(target, links=LINKS, count: int = 20000) -> torch.Tensor:
    """Dense points of the self-motion manifold of a 3R arm at tip position ``target``, in order
    along the curve (elbow-up branch forward, elbow-down branch backward): ``(M, 3)``.

    Parametrised by the end-link angle ``psi``: the wrist ``w = p - l3 (cos psi, sin psi)`` is
    solved in closed form by the 2R sub-chain. Valid when the manifold is a single loop on which
    every psi with a reachable wrist appears (true for the targets used in the tests).
    """
    l1, l2, l3 = links
    px, py = float(target[0]), float(target[1])
    psi = torch.linspace(-math.pi, math.pi, count, dtype=torch.float64)
    wx, wy = px - l3 * torch.cos(psi), py - l3 * torch.sin(psi)
    c2 = (wx**2 + wy**2 - l1**2 - l2**2) / (2 * l1 * l2)
    ok = c2.abs() <= 1
    psi, wx, wy, c2 = psi[ok], wx[ok], wy[ok], c2[ok]
    branches = []
    for sign in (1.0, -1.0):
        q2 = sign * torch.acos(c2)
        q1 = torch.atan2(wy, wx) - torch.atan2(l2 * torch.sin(q2), l1 + l2 * torch.cos(q2))
        q3 = psi - q1 - q2
        branches.append(wrap(torch.stack((q1, q2, q3), -1)))
    return torch.cat((branches[0], branches[1].flip(0)))


def loop_length(points: torch.Tensor) -> float:
    """Length of a closed polyline in the wrapped joint space."""
    d = wrap(torch.roll(points, -1, 0) - points)
    return float(torch.linalg.vector_norm(d, dim=-1).sum())


def nearest_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """For each row of ``a`` the wrapped distance to the nearest row of ``b``."""
    out = []
    for chunk in a.split(4096):
        d = wrap(chunk[:, None, :] - b[None, :, :])
        out.append(torch.linalg.vector_norm(d, dim=-1).amin(1))
    return torch.cat(out)


def x_task_surface(x: float = 0.05, links=LINKS, count: int = 120) -> torch.Tensor:
    """Dense points of the 2-D manifold ``{q : tip x = x}`` of the 3R arm: ``(M, 3)``.

    ``x = A cos q1 - B sin q1`` with ``A = l1 + l2 cos q2 + l3 cos(q2 + q3)``,
    ``B = l2 sin q2 + l3 sin(q2 + q3)``, so ``q1 = -atan2(B, A) +- acos(x / R)``, ``R = |(A, B)|``.
    """
    l1, l2, l3 = links
    g = torch.linspace(-math.pi, math.pi, count, dtype=torch.float64)
    q2, q3 = torch.meshgrid(g, g, indexing="ij")
    q2, q3 = q2.reshape(-1), q3.reshape(-1)
    A = l1 + l2 * torch.cos(q2) + l3 * torch.cos(q2 + q3)
    B = l2 * torch.sin(q2) + l3 * torch.sin(q2 + q3)
    R = torch.sqrt(A**2 + B**2)
    ok = R > abs(x) * 1.0001
    A, B, R, q2, q3 = A[ok], B[ok], R[ok], q2[ok], q3[ok]
    phi = torch.atan2(B, A)
    pts = [torch.stack((wrap(-phi + s * torch.acos(x / R)), q2, q3), -1) for s in (1.0, -1.0)]
    return torch.cat(pts)


def x_task_area(x: float = 0.05, links=LINKS, grid: int = 1200) -> float:
    """Area (rad^2) of ``{q : tip x = x}`` by the midpoint rule over ``(q1, q2)``: ``q3`` solves the task
    on two branches and the area element is ``|grad x| / |dx/dq3|``."""
    l1, l2, l3 = links
    h = 2 * math.pi / grid
    g = -math.pi + h * (torch.arange(grid, dtype=torch.float64) + 0.5)
    q1, q2 = torch.meshgrid(g, g, indexing="ij")
    c = (x - l1 * torch.cos(q1) - l2 * torch.cos(q1 + q2)) / l3
    ok = c.abs() < 1
    area = 0.0
    for sign in (1.0, -1.0):
        a = sign * torch.acos(c.clamp(-1, 1))  # q1 + q2 + q3
        d3 = -l3 * torch.sin(a)
        d2 = -l2 * torch.sin(q1 + q2) + d3
        d1 = -l1 * torch.sin(q1) + d2
        element = torch.sqrt(d1**2 + d2**2 + d3**2) / d3.abs().clamp_min(1e-30)
        area += float((element * ok).sum()) * h * h
    return area
