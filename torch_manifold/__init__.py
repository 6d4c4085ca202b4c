"""torch-manifold: solution manifolds of redundant robots as differentiable PyTorch objects.

Layers, from bottom to top:

* task maps (:mod:`torch_manifold.tasks`): ``p = f(q)`` with residuals and Jacobians;
* sampling (:mod:`torch_manifold.sampling`): Jacobian-guided traversal of ``f(q) = p*``;
* implicit model (:mod:`torch_manifold.gp`): a GP implicit surface with distance and gradient;
* queries (:mod:`torch_manifold.projection`): projection onto the manifold;
* integrations (:mod:`torch_manifold.integrations`): costs for torch optimisers and planners.
"""
from . import (
           integrations,  # optional theseus / pytorch-mppi adapters load lazily on attribute access
           kinematics,
           robots,
)
from .costs import ManifoldDistanceCost, TrajectoryCost, manifold_distance, smoothness_cost
from .field import FieldQuery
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

__version__ = "0.1.0"

__all__ = ["TaskMap", "PlanarArm", "FunctionTask", "ChainTask", "kinematics", "robots", "__version__", "ManifoldGP", "FieldQuery",
           "project", "ManifoldProjection", "path_to_manifold", "ManifoldPath", "manifold_solutions",
           "ManifoldSolutions", "ManifoldDistanceCost", "TrajectoryCost", "manifold_distance", "smoothness_cost",
           "integrations", "sample_manifold", "random_ik_samples", "solve_ik", "ManifoldSamples", "coverage_volume"]
