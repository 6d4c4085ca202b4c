"""Queries on a fitted field: projection onto the manifold, paths to it, and solutions drawn from it.

Written against the field protocol (:mod:`torch_manifold.projection._field`): any object with ``n``
and ``query(q) -> FieldQuery(phi, distance, gradient, distance_gradient)``, e.g. ``ManifoldGP``.
"""
from ..field import Field, check_field
from .path import ManifoldPath, path_to_manifold
from .refine import RefineResult, refine_to_task
from .solutions import ManifoldSolutions, farthest_point_indices, manifold_solutions
from .step import METHODS, ManifoldProjection, ProjectionResult, project, projection_step

__all__ = [
    "Field",
    "check_field",
    "project",
    "projection_step",
    "ProjectionResult",
    "ManifoldProjection",
    "METHODS",
    "path_to_manifold",
    "ManifoldPath",
    "refine_to_task",
    "RefineResult",
    "manifold_solutions",
    "ManifoldSolutions",
    "farthest_point_indices",
]
