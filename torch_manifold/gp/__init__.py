"""Implicit manifold model: the shifted GP implicit surface (GPIS) and its distance field.

* :class:`ManifoldGP` - ``nn.Module`` with ``fit``, ``forward`` (phi), ``gradient``, ``distance``, ``variance``, ``query``;
* :class:`FieldQuery` - named tuple ``(phi, distance, gradient, distance_gradient)``;
* :class:`SEKernel` - squared-exponential kernel, Euclidean or periodic-aware (chordal);
* :func:`default_lengthscale`, :data:`DEFAULT_NOISE` - the hyper-parameter rule (see :mod:`.hyper`).
"""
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
from .model import FieldQuery, ManifoldGP

__all__ = [
    "ManifoldGP",
    "FieldQuery",
    "SEKernel",
    "squared_distance",
    "default_lengthscale",
    "median_spacing",
    "DEFAULT_NOISE",
    "TWO_SCALE_LENGTHSCALE_PER_STEP",
    "TWO_SCALE_RATIO",
    "PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP",
    "PERIODIC_TWO_SCALE_RATIO",
    "LENGTHSCALE_PER_STEP",
]
