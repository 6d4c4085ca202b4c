"""Redundancy resolution over the whole manifold: which configuration of ``M(p*)`` to use, by a criterion.

* criteria (``nn.Module``, ``q (B, n) -> (B,)``, larger is better, differentiable, batched):
  :class:`Manipulability` (:mod:`.manipulability`, Yoshikawa's ``sqrt(det(J J^T))``), :class:`InverseCondition`
  (``sigma_min / sigma_max``), :class:`JointLimitMargin` (:mod:`.margin`), :class:`Clearance` (:mod:`.clearance`),
  :class:`PostureDistance` (:mod:`.posture`); :class:`WeightedSum`, :class:`Minimum` and any callable of that shape
  (:mod:`.criterion`);
* :func:`optimize_on_manifold` (:mod:`.optimize`): trace every component, the local maxima of each
  (:mod:`.candidates`), projected gradient ascent on the manifold with the shared solver (:mod:`.ascent`,
  :mod:`.tangent`), the best returned as a :class:`ManifoldOptimum` (:mod:`.optimum`) with the best of each component;
* :class:`ValueField` (:mod:`.field`): a criterion's values over the samples as a smooth field (value, gradient,
  variance), for planners.
"""
from .ascent import AscentSettings
from .clearance import Clearance
from .criterion import CallableCriterion, Criterion, Minimum, WeightedSum, as_criterion, evaluate, value_and_gradient
from .field import ValueField, ValueQuery
from .jacobian import task_jacobian
from .manipulability import InverseCondition, Manipulability
from .margin import JointLimitMargin
from .optimize import optimize_on_manifold
from .optimum import ManifoldOptimum
from .posture import PostureDistance
from .tangent import project_to_null, tangent_gradient

__all__ = [
    "Criterion", "CallableCriterion", "WeightedSum", "Minimum", "as_criterion", "evaluate", "value_and_gradient",
    "Manipulability", "InverseCondition", "JointLimitMargin", "Clearance", "PostureDistance", "task_jacobian",
    "optimize_on_manifold", "ManifoldOptimum", "AscentSettings", "project_to_null", "tangent_gradient",
    "ValueField", "ValueQuery",
]
