"""Jacobian-guided sampling of solution manifolds ``{q : f(q) = p*}`` (the paper's Section III-A).

* :func:`sample_manifold` - initial search, Newton / zigzag traversal, components, families;
* :func:`random_ik_samples` - the random-seed IK baseline;
* :func:`solve_ik` - batched damped Gauss-Newton;
* :func:`coverage_volume` - the paper's coverage metric;
* :mod:`~torch_manifold.sampling.families` - line / grid target families (the paper's tasks).
"""
from .families import (
    DOWN_QUATERNION,
    grid_targets,
    line_targets,
    paper_line_targets,
    paper_rectangle_targets,
    pose_values,
)
from .metrics import coverage_volume
from .random_ik import random_ik_samples
from .sampler import sample_manifold
from .samples import ManifoldSamples
from .solve import IKResult, random_configurations, solve_ik

__all__ = [
    "sample_manifold",
    "random_ik_samples",
    "solve_ik",
    "IKResult",
    "ManifoldSamples",
    "coverage_volume",
    "random_configurations",
    "line_targets",
    "grid_targets",
    "pose_values",
    "paper_line_targets",
    "paper_rectangle_targets",
    "DOWN_QUATERNION",
]
