"""The collision package's error class (a :class:`~torch_manifold.errors.ManifoldError`, so a ``ValueError``).

It is defined with the library's other errors (:mod:`torch_manifold.errors`), so that the samplers, which know no
collision model, raise the same class for a checker's bad answer.
"""
from __future__ import annotations

from ..errors import CollisionError

__all__ = ["CollisionError"]
