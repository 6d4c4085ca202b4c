"""The collision package's error class (a :class:`~torch_manifold.errors.ManifoldError`, so a ``ValueError``)."""
from __future__ import annotations

from ..errors import ManifoldError


class CollisionError(ManifoldError):
    """Bad collision input: a shape with a non-positive radius, NaN centres, a wrong shape, an unknown link, ..."""


__all__ = ["CollisionError"]
