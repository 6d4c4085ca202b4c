"""Implicit manifold model: the shifted GP implicit surface (GPIS) and its distance field.

* :class:`ManifoldGP` - ``nn.Module`` with ``fit``, ``forward`` (phi), ``gradient``, ``distance``, ``variance``,
  ``query`` (:mod:`.model`);
* :class:`FieldQuery` - named tuple ``(phi, distance, gradient, distance_gradient)`` (defined in
  :mod:`torch_manifold.field`, re-exported here);
* :class:`SEKernel` - squared-exponential kernel, Euclidean or periodic-aware (chordal) (:mod:`.kernels`);
* :func:`default_lengthscale`, :data:`DEFAULT_NOISE` - the hyper-parameter rule (:mod:`.hyper`).

Inside: :mod:`.fitting` (exact / sparse / wrap-mode fits), :mod:`.distance` (the kernel inversion),
:mod:`.evaluation` (kernel sums and their autograd node), :mod:`.diagnostics` (variance, conditioning),
:mod:`.dense` and :mod:`.sparse` (the linear solves).
"""
from ..field import FieldQuery
from .distance import DistanceRule, invert, phi_floor
from .hyper import (
    DEFAULT_NOISE,
    LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_RATIO,
    TWO_SCALE_LENGTHSCALE_PER_STEP,
    TWO_SCALE_RATIO,
    default_lengthscale,
    median_spacing,
)
from .kernels import SEKernel, squared_distance
from .model import ManifoldGP

__all__ = [
    "ManifoldGP",
    "FieldQuery",
    "SEKernel",
    "squared_distance",
    "DistanceRule",
    "invert",
    "phi_floor",
    "default_lengthscale",
    "median_spacing",
    "DEFAULT_NOISE",
    "TWO_SCALE_LENGTHSCALE_PER_STEP",
    "TWO_SCALE_RATIO",
    "PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP",
    "PERIODIC_TWO_SCALE_RATIO",
    "LENGTHSCALE_PER_STEP",
]
