"""One chunk of a collision model's clearance query: the world and self minima of a few configurations.

:class:`~.model.CollisionModel` splits a batch into chunks (at most ``CHUNK_ELEMENTS`` pair distances each) and hands
each to one of these, with the model's buffers (``radii``, the ``_ob_*`` packed world, the ``_self_*`` pairs;
:mod:`.sphere_layout`, :func:`.shapes.pack_obstacles`):

* :func:`chunk_on_tensors` - the torch kernels (:mod:`._kernels`);
* :func:`chunk_on_arrays` - the same values and closest pairs on numpy arrays (:mod:`._kernels_numpy`), the smooth
  minima from the compiled loop (:mod:`.compiled_clearance`) when numba is there and no closest pair is asked for;
* :func:`smooth_value_and_gradient` - the smooth clearance and its gradient by one autograd pass per chunk.

The hot path, per chunk: one :meth:`CompiledChain.joint_frames`, one small GEMM per
joint frame that carries spheres for every sphere centre (component-major ``(3, S, B)``), then for the
hard min a pass over every (sphere, object) and self pair without autograd, in place; when a gradient
is wanted, the closest pair of each configuration is evaluated again with autograd (its gradient is
the hard min's gradient). ``smooth=t`` evaluates every pair with autograd and returns ``-t logsumexp(-d / t)``,
never above the hard min. Torch throughout: autograd, CUDA and ``.to(dtype)`` work (float16 and bfloat16 are
refused with a ``CollisionError``, as half-precision tasks are); no host sync except
the input check. The one exception is a contained fast path: a plain CPU float64 chunk of at most
:data:`~.model.NUMPY_MAX_ROWS` rows (no gradient wanted; hard or smooth min) runs the same formulas on numpy arrays
(:mod:`._kernels_numpy`), where a clearance query of a few dozen rows costs about half as much; with numba
installed its smooth queries, and :meth:`~.model.CollisionModel.smooth_distance_and_gradient` (the smooth clearance
with its gradient, what trajectory optimisers need) for any plain CPU float64 batch, run as one compiled loop
per configuration (:mod:`.compiled_clearance`: about 6 us per Panda configuration with its gradient, against
about 65 us by autograd).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ..kinematics.numpy_chain import CheckedNumpyChain
from . import _kernels_numpy
from ._kernels import closest_world, self_min, self_pair, self_rows, world_pair, world_rows
from .compiled_clearance import smooth_clearance

Tensor = torch.Tensor


def softmin(d: Tensor, temperature: float, dim: int = 0) -> Tensor:
    """``-t logsumexp(-d / t)`` over ``dim`` (a lower bound of the min, within ``t log(count)``)."""
    return -temperature * torch.logsumexp(-d / temperature, dim=dim)


def chunk_on_tensors(buf: dict[str, Tensor], X: Tensor, smooth: float | None, detail: bool) -> tuple[Tensor, ...]:
    """``(world, self)`` minima ``(B,)`` at the sphere centres ``X (3, S, B)``, plus the argmin indices (world
    row ``element * S + sphere``, self pair; ``-1`` where nothing is checked) when ``detail``; ``smooth``: the
    temperature of the smooth min, ``None`` for the hard min."""
    B = X.shape[-1]
    inf = X.new_full((B,), float("inf"))
    none = torch.full((B,), -1, dtype=torch.long, device=X.device)
    world, self_d, wi, si = inf, inf, none, none
    grad = X.requires_grad
    self_i, self_j, self_rsum = buf["_self_i"], buf["_self_j"], buf["_self_rsum"]
    if buf["_ob_owner"].shape[0]:
        if smooth is None:
            world, wi = closest_world(buf, X)
            world = world_pair(buf, X, wi) if grad else world
        else:
            Dw = world_rows(buf, X).reshape(-1, B)  # row = element * S + sphere
            world = softmin(Dw, smooth)
            wi = Dw.detach().argmin(0) if detail else wi
    if self_i.shape[0]:
        if smooth is None:
            self_d, si = self_min(X.detach(), self_i, self_j, self_rsum)
            self_d = self_pair(X, self_i, self_j, self_rsum, si) if grad else self_d
        else:
            Ds = self_rows(X, self_i, self_j, self_rsum)
            self_d = softmin(Ds, smooth)
            si = Ds.detach().argmin(0) if detail else si
    return (world, self_d, wi, si) if detail else (world, self_d)


def chunk_on_arrays(twin: CheckedNumpyChain, buf: dict[str, np.ndarray], q: np.ndarray, smooth: float | None,
                    detail: bool) -> tuple[Tensor, ...]:
    """:func:`chunk_on_tensors` of float64 configurations ``q (B, n)`` on arrays: ``twin`` the model's numpy chain
    (checked), ``buf`` its buffers as numpy views; the results as tensors."""
    compiled = twin.compiled
    if compiled is not None and smooth is not None and not detail:
        world, self_d, _, _ = smooth_clearance(compiled, buf, q, smooth, False)
        return torch.from_numpy(world), torch.from_numpy(self_d)
    X = _kernels_numpy.centres(buf["_W"], twin.joint_frames(q), buf["_frames_used"])
    B = q.shape[0]
    world, wi = np.full(B, np.inf), np.full(B, -1)
    self_d, si = world.copy(), wi.copy()
    if buf["_ob_owner"].shape[0]:
        Dw = _kernels_numpy.world_rows(buf, X)
        world, wi = _kernels_numpy.min_rows(Dw)
        world = world if smooth is None else _kernels_numpy.softmin(Dw, smooth)
    if buf["_self_i"].shape[0]:
        Ds = _kernels_numpy.self_rows(X, buf["_self_i"], buf["_self_j"], buf["_self_rsum"])
        self_d, si = _kernels_numpy.min_rows(Ds)
        self_d = self_d if smooth is None else _kernels_numpy.softmin(Ds, smooth)
    out = (world, self_d, wi, si) if detail else (world, self_d)
    return tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in out)


def smooth_value_and_gradient(clearance: Callable[[Tensor], Tensor], q: Tensor, rows: int) -> tuple[Tensor, Tensor]:
    """The smooth clearance ``(B,)`` (``clearance(q)``) and its gradient ``(B, n)`` at ``q: (B, n)`` by autograd,
    one pass per chunk of ``rows`` configurations (the graph of one chunk is held at a time), no graph kept; the
    gradient is zero where the clearance is ``+inf`` (nothing to check)."""
    parts = [_value_and_gradient(clearance, q[i:i + rows]) for i in range(0, q.shape[0], rows)]
    if len(parts) == 1:
        return parts[0]
    return torch.cat([c for c, _ in parts]), torch.cat([g for _, g in parts])


def _value_and_gradient(clearance: Callable[[Tensor], Tensor], q: Tensor) -> tuple[Tensor, Tensor]:
    x = q.detach().clone().requires_grad_(True)
    with torch.enable_grad():
        c = clearance(x)
        (grad,) = torch.autograd.grad(c.sum(), x) if x.shape[0] else (torch.zeros_like(x),)
    return c.detach(), torch.where(torch.isinf(c.detach()).unsqueeze(-1), 0.0, grad)


def array_views(model: torch.nn.Module) -> dict[str, np.ndarray]:
    """``model``'s buffers as numpy views by name, kept (in ``model.__dict__``) while the buffer tensors are the same
    objects (the views keep them alive, so their ids stay theirs); rebuilt after ``.to()``, ``set_obstacles`` or
    any re-registration."""
    key = tuple(map(id, model._buffers.values()))
    cached = model.__dict__.get("_arrays_cache")
    if cached is None or cached[0] != key:
        cached = (key, {name: t.numpy() for name, t in model._buffers.items() if t is not None})
        model.__dict__["_arrays_cache"] = cached
    return cached[1]
