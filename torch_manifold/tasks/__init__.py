"""Task maps ``p = f(q)``: the objects whose level sets are the solution manifolds."""
from .base import TaskMap
from .chain import ChainTask
from .function import FunctionTask
from .planar import PlanarArm

__all__ = ["TaskMap", "PlanarArm", "FunctionTask", "ChainTask"]
