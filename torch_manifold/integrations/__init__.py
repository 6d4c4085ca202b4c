"""Adapters that put the manifold field inside optimisers and planners.

* :mod:`.optim`: trajectories optimised with ``torch.optim`` (no extra dependency);
* :mod:`.theseus`: a ``theseus`` ``CostFunction`` (needs ``theseus-ai``);
* :mod:`.mppi`: costs and a controller for ``pytorch_mppi.MPPI`` (needs ``pytorch-mppi``).

Submodules with optional dependencies are imported on first attribute access, so
``import torch_manifold`` works without them.
"""
from __future__ import annotations

import importlib
from typing import Any

from .optim import TrajectoryOptimResult, minimise, optimize_trajectory

_LAZY = {
    "ManifoldDistanceCostFunction": "theseus",
    "closest_point_layer": "theseus",
    "closest_point": "theseus",
    "ManifoldMPPICost": "mppi",
    "joint_velocity_dynamics": "mppi",
    "make_mppi": "mppi",
}

__all__ = ["optimize_trajectory", "minimise", "TrajectoryOptimResult", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
