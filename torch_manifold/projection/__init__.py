"""Queries on a fitted field: projection onto the manifold, paths to it, and solutions drawn from it.

Written against the field contract (:mod:`torch_manifold.field`): any object with ``n`` and
``query(q) -> FieldQuery(phi, distance, gradient, distance_gradient)``, e.g. ``ManifoldGP``.

* :mod:`.step`: the raw step formulas (:func:`projection_step`);
* :mod:`.iterate`: the safeguarded iteration (:func:`project`, :class:`ProjectionResult`), with per-row
  statuses (:mod:`.status`: ``STATUSES``) and an optional collision test;
* :mod:`.layer`: :class:`ManifoldProjection`, the same as an ``nn.Module``;
* :mod:`.refine`: exact refinement on the task (:func:`refine_to_task`, the library's shared solver);
* :mod:`.path`: field-following paths (:func:`path_to_manifold`);
* :mod:`.solutions`: spread solutions drawn from the field (:func:`manifold_solutions`).
"""
from ..field import Field, check_field
from .iterate import ProjectionResult, project
from .layer import ManifoldProjection
from .path import ManifoldPath, path_to_manifold
from .refine import RefineResult, refine_to_task
from .solutions import ManifoldSolutions, farthest_point_indices, manifold_solutions
from .status import STATUSES, CollisionTest
from .step import METHODS, projection_step

__all__ = [
    "Field",
    "check_field",
    "project",
    "projection_step",
    "ProjectionResult",
    "ManifoldProjection",
    "METHODS",
    "STATUSES",
    "CollisionTest",
    "path_to_manifold",
    "ManifoldPath",
    "refine_to_task",
    "RefineResult",
    "manifold_solutions",
    "ManifoldSolutions",
    "farthest_point_indices",
]
