"""Task maps ``p = f(q)``: the objects whose level sets are the solution manifolds.

* :mod:`~torch_manifold.tasks.base`: :class:`TaskMap` (validated API, the unchecked ``linearize``
  hot path, ``seed_bounds``) and the seed-range constants;
* :mod:`~torch_manifold.tasks.planar`, :mod:`~torch_manifold.tasks.function`: :class:`PlanarArm`,
  :class:`FunctionTask`;
* :mod:`~torch_manifold.tasks.chain`: :class:`ChainTask` (serial-chain end-link kinds: the classes of
  :mod:`~torch_manifold.tasks.kinds`, one module per kind), with :mod:`~torch_manifold.tasks.axis` (the axis
  error), :mod:`~torch_manifold.tasks.targets` (pose and rotation checks) and its small-batch backend
  (:mod:`~torch_manifold.tasks.small_batch`, :mod:`~torch_manifold.tasks.end_error_numpy`).
"""
from .base import SEED_RANGE_PRISMATIC, SEED_RANGE_REVOLUTE, TaskMap
from .chain import ChainTask
from .function import FunctionTask
from .planar import PlanarArm

__all__ = ["TaskMap", "PlanarArm", "FunctionTask", "ChainTask", "SEED_RANGE_REVOLUTE", "SEED_RANGE_PRISMATIC"]
