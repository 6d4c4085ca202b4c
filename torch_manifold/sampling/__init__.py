"""Jacobian-guided sampling of solution manifolds ``{q : f(q) = p*}`` (the paper's Section III-A).

* :func:`sample_manifold` - initial search, Newton / zigzag traversal, components, families;
* :func:`random_ik_samples` - the random-guess IK baseline;
* :func:`solve_ik` - validated batched damped Gauss-Newton inside the enforced joint limits;
* :func:`coverage_volume` - the paper's coverage metric;
* :mod:`~torch_manifold.sampling.families` - line / grid target families (the paper's tasks).

Inside: :mod:`.settings` (validated run settings), :mod:`.seeds` (guesses and the initial search),
:mod:`.tracer` (1-D traversal: predict, correct, tangent, close, join, assemble) with its closure test in
:mod:`.closure`, :mod:`.frontier` (k-D exploration) with bounded-memory radius queries in :mod:`.neighbours`,
:mod:`.diagnostics` (warnings) and :mod:`.samples` (the result type).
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
from .seeds import random_configurations
from .solve import IKResult, solve_ik
from .tracer import TraceOptions

__all__ = [
    "sample_manifold",
    "random_ik_samples",
    "solve_ik",
    "IKResult",
    "ManifoldSamples",
    "TraceOptions",
    "coverage_volume",
    "random_configurations",
    "line_targets",
    "grid_targets",
    "pose_values",
    "paper_line_targets",
    "paper_rectangle_targets",
    "DOWN_QUATERNION",
]
