"""Closed-form self-motion manifold of the 3-link planar arm (unit links), used by the viz tests.

For a tip target ``p*`` and an absolute angle ``t`` of the last link, the wrist sits at
``p* - (cos t, sin t)`` and the first two joints follow from two-link IK (elbow up and down).
"""
from __future__ import annotations

import math

import torch

from torch_manifold import PlanarArm

TARGET = (1.2, 1.0)


def planar_manifold(target=TARGET, points: int = 240) -> tuple[PlanarArm, torch.Tensor]:
    """``(task, q (M, 3))`` with ``task(q) == target`` up to round-off."""
    task = PlanarArm((1.0, 1.0, 1.0))
    t = torch.linspace(-math.pi, math.pi, points, dtype=torch.float64)
    wrist = torch.tensor(target, dtype=torch.float64) - torch.stack((t.cos(), t.sin()), -1)
    c2 = ((wrist**2).sum(-1) - 2.0) / 2.0
    ok = c2.abs() <= 1.0
    out = []
    for sign in (1.0, -1.0):
        q2 = sign * torch.acos(c2[ok])
        q1 = torch.atan2(wrist[ok, 1], wrist[ok, 0]) - torch.atan2(torch.sin(q2), 1.0 + torch.cos(q2))
        out.append(task.wrap(torch.stack((q1, q2, t[ok] - q1 - q2), -1)))
    return task, torch.cat(out)
