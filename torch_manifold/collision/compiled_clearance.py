"""The compiled twin of the collision model's smooth clearance, with its gradient (numba, the ``[fast]`` extra).

``CollisionModel.smooth_distance_and_gradient`` and the model's smooth queries on arrays run here when numba is
installed: one machine-code pass per
configuration computes the joint frames, the sphere centres, every world and self row, their smooth minima and
the gradient (the soft-min weights carried through the rows' ``d d / d X`` and the chain's joint axes). The
torch kernels (:mod:`._kernels`, with autograd for the gradient) and their numpy twins (:mod:`._kernels_numpy`)
stay the reference; ``tests/test_collision_compiled.py`` holds them equal.
"""
from __future__ import annotations

import numpy as np

from ..jit import lazy_loop
from ..kinematics.numba_chain import NumbaChain

_loop = lazy_loop("torch_manifold.compiled.clearance", "smooth_clearance")


def smooth_clearance(chain: NumbaChain, buf: dict[str, np.ndarray], q: np.ndarray, temperature: float,
                     want_grad: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``world, self, combined (B,)`` smooth clearances and the combined one's gradient ``(B, n)`` (zeros without
    ``want_grad``) of float64 ``q (B, n)``; ``buf``: the model's buffers as arrays (``CollisionModel``'s names)."""
    return _loop()(np.ascontiguousarray(q, dtype=np.float64), *chain.arrays, buf["_sphere_anchor"],
                   buf["_sphere_local"], buf["_ob_sphere_c"], buf["_ob_sphere_rsum"], buf["_ob_box_c"],
                   buf["_ob_box_R"], buf["_ob_box_h"], buf["radii"], buf["_ob_capsule_a"], buf["_ob_capsule_d"],
                   buf["_ob_capsule_rsum"], buf["_self_i"], buf["_self_j"], buf["_self_rsum"], float(temperature),
                   bool(want_grad))
