"""Squared-exponential kernel on joint space, Euclidean or periodic-aware.

The paper (Sec. III-B) uses ``k(q, q') = exp(-||q - q'||^2 / (2 l^2))`` on angles wrapped to
``[-pi, pi]``. That cuts a manifold which crosses the wrap boundary into two pieces whose ends
are ``2 pi`` apart in the kernel although they are the same configuration.

:class:`SEKernel` optionally replaces the difference of a periodic joint by its *chordal* form
``2 sin(dq / 2)``, i.e. ``dq^2 -> 4 sin^2(dq / 2) = 2 - 2 cos(dq)``. This is

* smooth everywhere (no kink at ``dq = +-pi`` as with wrapping the difference),
* equal to ``dq^2`` to second order, so near the manifold distances are joint-space distances,
* exactly a Euclidean SE kernel on the feature map ``e(q) = [q_free, cos q_p, sin q_p]``, so the
  fast ``|x|^2 + |y|^2 - 2 x.y`` expansion with a single matmul still applies.

Far from the manifold the chordal distance of a joint saturates at 2 (instead of ``pi``); the
distance field is then a chordal distance on the torus. Document this when comparing with a
wrapped (geodesic) ground truth.

``mode="wrap"`` instead uses the *periodised* SE kernel ``sum_m k(q, x + 2 pi m)`` (positive definite,
smooth, the geodesic torus distance): the features are the wrapped angles and
:func:`periodic_images` adds ghost copies of the samples near the ``+-pi`` faces, so the same
one-matmul expansion applies. Images farther than ``radius`` are dropped (kernel ``< exp(-radius^2 / 2 l^2)``).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from ..errors import ManifoldError
from ..validation import check_positive

Tensor = torch.Tensor


def squared_distance(a: Tensor, b: Tensor, a_sq: Tensor | None = None, b_sq: Tensor | None = None) -> Tensor:
    """Pairwise squared distances ``(A, B)`` of rows of ``a: (A, D)`` and ``b: (B, D)``.

    Uses ``|a|^2 + |b|^2 - 2 a.b`` (one matmul) and clamps round-off negatives to 0.
    """
    a_sq = (a * a).sum(-1) if a_sq is None else a_sq
    b_sq = (b * b).sum(-1) if b_sq is None else b_sq
    d2 = torch.addmm(b_sq.unsqueeze(0), a, b.transpose(0, 1), beta=1.0, alpha=-2.0)
    d2.add_(a_sq.unsqueeze(1))
    return d2.clamp_min_(0.0)


def small_tensor(value: Any, dtype: Any, device: torch.device | None = None) -> Tensor:
    """A tensor of a Python scalar or list, built through numpy (``dtype`` a numpy dtype): about a fifth of
    ``torch.tensor``'s cost, which is most of a small model's construction."""
    t = torch.from_numpy(np.array(value, dtype=dtype))
    return t if device is None or device.type == "cpu" else t.to(device)


class SEKernel(nn.Module):
    """Squared-exponential kernel ``k = exp(-r^2 / (2 l^2))`` with optional chordal periodic joints.

    Args:
        n: configuration dimension.
        lengthscale: ``l > 0`` (radians for joint angles).
        periodic: ``None``/``False`` (Euclidean, as in the paper), ``True`` (all joints periodic) or an
            ``(n,)`` bool mask of periodic joints, which then use the chordal difference ``2 sin(dq/2)``.

    Buffers: ``lengthscale`` (0-d float64), ``periodic`` ``(n,)`` bool.
    ``features(q): (B, n) -> (B, D)`` with ``D = n + #periodic``; ``forward(a, b) -> (A, B)``.
    """

    lengthscale: Tensor
    periodic: Tensor
    wrap: Tensor
    _free_index: Tensor
    _periodic_index: Tensor
    _joint_order: Tensor
    _wrap: bool
    _free_idx: list[int]
    _per_idx: list[int]

    def __init__(
        self, n: int, lengthscale: float = 1.0, periodic: bool | Tensor | None = None, mode: str = "chordal"
    ) -> None:
        super().__init__()
        n = int(n)
        if n < 1:
            raise ManifoldError(f"configuration dimension n must be >= 1, got {n}")
        l = check_positive(lengthscale, "lengthscale")
        if periodic is None or periodic is False or periodic is True:
            mask = small_tensor([bool(periodic)] * n, np.bool_)
        else:
            mask = torch.as_tensor(periodic, dtype=torch.bool).reshape(-1)
            if mask.numel() != n:
                raise ManifoldError(f"periodic mask must have {n} entries, got {mask.numel()}")
        if mode not in ("chordal", "wrap"):
            raise ManifoldError(f"periodic mode must be 'chordal' or 'wrap', got {mode!r}")
        buffers = self._buffers  # direct writes: nn.Module's register_buffer checks cost ~5 us each on a fit
        buffers["lengthscale"] = small_tensor(l, np.float64)
        buffers["periodic"] = mask
        buffers["wrap"] = small_tensor(mode == "wrap", np.bool_)
        self._update_index(mask.tolist(), mode == "wrap")

    def _update_index(self, flags: list[bool] | None = None, wrap: bool | None = None) -> None:
        """The column lists and index buffers of the feature map, from the ``periodic`` and ``wrap`` buffers (or
        their values, passed by the constructor)."""
        flags = self.periodic.tolist() if flags is None else flags
        wrap = (bool(self.wrap) if wrap is None else wrap) and any(flags)
        if wrap:  # wrapped angles are the features: no cos/sin columns
            free, per = list(range(len(flags))), []
        else:
            free, per = [j for j, p in enumerate(flags) if not p], [j for j, p in enumerate(flags) if p]
        self.__dict__.update(_wrap=wrap, _free_idx=free, _per_idx=per)  # plain attributes, past nn.Module's __setattr__
        order = free + per
        inverse = [0] * len(order)
        for position, joint in enumerate(order):
            inverse[joint] = position
        dev = self._buffers["periodic"].device  # type: ignore[union-attr]
        # feature columns [free, cos(periodic), sin(periodic)] back to joint order (non-persistent: follows .to())
        for name, index in (("_free_index", free), ("_periodic_index", per), ("_joint_order", inverse)):
            self._buffers[name] = small_tensor(index, np.int64, dev)
            self._non_persistent_buffers_set.add(name)

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any, **kwargs: Any) -> None:  # torch hook
        key = prefix + "periodic"
        if key in state_dict and state_dict[key].shape != self.periodic.shape:
            self.periodic = torch.zeros_like(state_dict[key], dtype=torch.bool)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._update_index()

    @property
    def n(self) -> int:
        return self.periodic.numel()

    @property
    def is_periodic(self) -> bool:
        return len(self._per_idx) > 0 or self._wrap

    @property
    def wraps(self) -> bool:
        """Periodised ("wrap") mode: features are wrapped angles, samples need :func:`periodic_images`."""
        return self._wrap

    @property
    def feature_dim(self) -> int:
        return self.n + len(self._per_idx)

    def features(self, q: Tensor) -> Tensor:
        """Feature map ``e(q): (..., n) -> (..., D)``; the identity for a Euclidean kernel."""
        if self._wrap:
            wrapped = torch.remainder(q + math.pi, 2 * math.pi) - math.pi
            return torch.where(self.periodic, wrapped, q)
        if not self._per_idx:
            return q
        if not self._free_idx:
            return torch.cat((torch.cos(q), torch.sin(q)), dim=-1)
        qp = q.index_select(-1, self._periodic_index)
        return torch.cat((q.index_select(-1, self._free_index), torch.cos(qp), torch.sin(qp)), dim=-1)

    def configurations(self, e: Tensor) -> Tensor:
        """Inverse of :meth:`features`: ``(..., D) -> (..., n)``; periodic joints of the chordal features come back
        as ``atan2(sin, cos)`` in ``(-pi, pi]`` (the same angle modulo ``2 pi``), wrap-mode features as they are."""
        if self._wrap or not self._per_idx:
            return e
        nf, npd = len(self._free_idx), len(self._per_idx)
        angles = torch.atan2(e[..., nf + npd:], e[..., nf:nf + npd])
        if nf == 0:
            return angles
        return torch.cat((e[..., :nf], angles), dim=-1).index_select(-1, self._joint_order)

    def pullback(self, q: Tensor, g: Tensor) -> Tensor:
        """Map a feature-space gradient ``g: (..., D)`` to joint space ``(..., n)`` (chain rule of ``e``)."""
        if not self._per_idx:
            return g
        nf, npd = len(self._free_idx), len(self._per_idx)
        qp = q if nf == 0 else q.index_select(-1, self._periodic_index)
        gp = torch.cos(qp) * g[..., nf + npd:] - torch.sin(qp) * g[..., nf:nf + npd]
        if nf == 0:
            return gp
        return torch.cat((g[..., :nf], gp), dim=-1).index_select(-1, self._joint_order)

    def forward(self, a: Tensor, b: Tensor) -> Tensor:
        """Kernel matrix ``(A, B)`` between configurations ``a: (A, n)`` and ``b: (B, n)`` (chordal or
        Euclidean; in wrap mode the nearest-image kernel of the wrapped angles)."""
        if self._wrap:
            diff = torch.remainder(a.unsqueeze(1) - b.unsqueeze(0) + math.pi, 2 * math.pi) - math.pi
            diff = torch.where(self.periodic, diff, a.unsqueeze(1) - b.unsqueeze(0))
            return torch.exp(diff.square().sum(-1) * (-0.5 / float(self.lengthscale) ** 2))
        l2 = float(self.lengthscale) ** 2
        return torch.exp(squared_distance(self.features(a), self.features(b)).mul_(-0.5 / l2))

    def extra_repr(self) -> str:
        mode = ", mode='wrap'" if self._wrap else ""
        return f"n={self.n}, lengthscale={float(self.lengthscale):.4g}, periodic={self.periodic.tolist()}{mode}"


def periodic_images(points: Tensor, periodic: Tensor, radius: float) -> tuple[Tensor, Tensor]:
    """Samples plus their ``+-2 pi`` copies within ``radius`` of the ``+-pi`` faces (corners included).

    ``points: (N, n)`` wrapped angles -> ``images (N', n)`` (the originals first) and ``source (N',)``, the
    row of ``points`` each image copies."""
    images = points
    source = torch.arange(points.shape[0], device=points.device)
    for j in torch.nonzero(periodic.cpu()).reshape(-1).tolist():
        hi = images[:, j] > math.pi - radius
        lo = images[:, j] < -math.pi + radius
        up, down = images[lo].clone(), images[hi].clone()
        up[:, j] += 2 * math.pi
        down[:, j] -= 2 * math.pi
        images = torch.cat((images, up, down))
        source = torch.cat((source, source[lo], source[hi]))
    return images, source
