"""Clearance: the collision model's signed distance as a criterion (farther from obstacles is better)."""
from __future__ import annotations

from typing import Any

import torch

from ..errors import ManifoldTypeError
from .criterion import Criterion

Tensor = torch.Tensor


class Clearance(Criterion):
    """The signed clearance ``collision(q) (B,)`` in metres (negative: penetration): ``(B, n) -> (B,)``.

    For a :class:`~torch_manifold.collision.CollisionModel` this is the sphere model's distance, which is what is
    differentiable; its ``is_free`` (what the optimiser keeps) lets the exact narrow phase decide the spheres' overshoot
    band, so a configuration it calls free may show a clearance slightly below zero here.

    Args:
        collision: a :class:`~torch_manifold.collision.CollisionModel` (or any module / callable
            ``q (B, n) -> (B,)`` signed distance).
        smooth: temperature (m) of the model's smooth minimum over pairs, ``None`` the hard minimum (its gradient is
            the closest pair's), ``...`` the model's default.
    """

    def __init__(self, collision: Any, smooth: Any = None) -> None:
        super().__init__()
        if not callable(collision):
            raise ManifoldTypeError(f"Clearance needs a collision model, got {type(collision).__name__}")
        self.collision = collision
        self.smooth = smooth

    def forward(self, q: Tensor) -> Tensor:
        if self.smooth is ... or not hasattr(self.collision, "smooth_distance_and_gradient"):
            return self.collision(q)
        return self.collision(q, smooth=self.smooth)
