"""torch-manifold: solution manifolds of redundant robots as differentiable PyTorch objects.

Layers, from bottom to top:

* task maps (:mod:`torch_manifold.tasks`, :mod:`torch_manifold.kinematics`): ``p = f(q)`` with residuals
  and Jacobians;
* solvers (:mod:`torch_manifold.solvers`): the one least-squares loop for ``f(q) = p*``;
* sampling (:mod:`torch_manifold.sampling`): Jacobian-guided traversal of ``f(q) = p*``;
* implicit model (:mod:`torch_manifold.gp`): a GP implicit surface with distance and gradient, behind the
  field contract of :mod:`torch_manifold.field`;
* queries (:mod:`torch_manifold.projection`): projection onto the manifold, paths, solutions;
* geometry (:mod:`torch_manifold.collision`): robot spheres and world objects as a signed distance;
* integrations (:mod:`torch_manifold.costs`, :mod:`torch_manifold.integrations`): costs and adapters for torch
  optimisers and planners;
* planning (:mod:`torch_manifold.planning`): self-motion, task-path and reach-the-manifold planners around
  obstacles.
"""
from . import collision, integrations, kinematics, planning, redundancy, robots
from .collision import CollisionModel
from .costs import ManifoldDistanceCost, TrajectoryCost, manifold_distance, smoothness_cost
from .field import Field, FieldQuery
from .gp import ManifoldGP
from .projection import (
    ManifoldPath,
    ManifoldProjection,
    ManifoldSolutions,
    manifold_solutions,
    path_to_manifold,
    project,
)
from .sampling import ManifoldSamples, coverage_volume, random_ik_samples, sample_manifold, solve_ik
from .tasks import ChainTask, FunctionTask, PlanarArm, TaskMap

__version__ = "0.2.0"

__all__ = [
    "TaskMap", "PlanarArm", "FunctionTask", "ChainTask", "kinematics", "robots",
    "sample_manifold", "random_ik_samples", "solve_ik", "ManifoldSamples", "coverage_volume",
    "ManifoldGP", "Field", "FieldQuery",
    "project", "ManifoldProjection", "path_to_manifold", "ManifoldPath", "manifold_solutions", "ManifoldSolutions",
    "collision", "CollisionModel", "planning", "redundancy",
    "ManifoldDistanceCost", "TrajectoryCost", "manifold_distance", "smoothness_cost", "integrations",
    "__version__",
]
