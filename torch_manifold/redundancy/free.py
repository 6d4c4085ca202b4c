"""The collision test the optimiser keeps: ``q (B, n) -> (free (B,) bool, clearance (B,) or None)``.

From a :class:`~torch_manifold.collision.CollisionModel` (its hard-min distance, then ``decide_free``: the spheres
with the exact narrow phase in their overshoot band, the same decision as ``is_free``) or any callable ``q -> (B,)``
read as bools (free) or signed distances (free above ``margin``). The clearance, where there is one, lets the ascent
aim a step at the obstacle's boundary instead of halving towards it.
"""
from __future__ import annotations

from typing import Any, Callable

import torch

from ..errors import ManifoldError, ManifoldTypeError

Tensor = torch.Tensor
FreeTest = Callable[[Tensor], "tuple[Tensor, Tensor | None]"]


def free_test(collision: Any, margin: float = 0.0) -> FreeTest | None:
    """``None`` for no collision model, else the test of the module docstring."""
    if collision is None:
        return None
    if hasattr(collision, "decide_free"):
        def model_test(q: Tensor) -> tuple[Tensor, Tensor | None]:
            with torch.no_grad():
                d = collision(q, smooth=None)
                return collision.decide_free(q, d, margin), d.to(q.dtype)

        return model_test
    if not callable(collision):
        raise ManifoldTypeError(f"collision must be a CollisionModel or a callable, got {type(collision).__name__}")

    def test(q: Tensor) -> tuple[Tensor, Tensor | None]:
        with torch.no_grad():
            out = torch.as_tensor(collision(q))
        if out.shape != (q.shape[0],):
            raise ManifoldError(f"collision must map q ({q.shape[0]}, n) to ({q.shape[0]},), got {tuple(out.shape)}")
        if out.dtype == torch.bool:
            return out, None
        if bool(torch.isnan(out).any()):
            raise ManifoldError("collision returned a NaN signed distance")
        return out > margin, out.to(q.dtype)

    return test
