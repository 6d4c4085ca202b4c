"""A criterion's values over manifold samples as a smooth field: value, gradient and variance near the manifold.

:class:`ValueField` is Gaussian-process regression of the values at the samples (squared-exponential kernel on the
joint distance, wrapped on periodic joints; constant mean, the values' average): ``query(q)`` gives the predicted
value ``(B,)``, its gradient ``(B, n)`` and the predictive variance ``(B,)`` (near 0 at the samples, the values'
variance far from them). A planner can read a criterion from it where evaluating the criterion itself is costly,
and the variance says where the field knows nothing.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..errors import ManifoldError
from ..sampling import ManifoldSamples
from ..space import wrap_difference
from ..validation import check_finite, check_positive

Tensor = torch.Tensor


@dataclass
class ValueQuery:
    """``value (B,)``, ``gradient (B, n)``, ``variance (B,)`` of a :class:`ValueField` at ``q (B, n)``."""

    value: Tensor
    gradient: Tensor
    variance: Tensor


class ValueField(nn.Module):
    """GP regression of criterion values over samples (module docstring). Build with :meth:`fit`."""

    X: Tensor
    alpha: Tensor
    L: Tensor
    periodic: Tensor

    def __init__(self, X: Tensor, alpha: Tensor, L: Tensor, mean: float, scale: float, lengthscale: float,
                 periodic: Tensor) -> None:
        super().__init__()
        self.register_buffer("X", X)
        self.register_buffer("alpha", alpha)
        self.register_buffer("L", L)
        self.register_buffer("periodic", periodic)
        self.mean, self.scale, self.lengthscale = float(mean), float(scale), float(lengthscale)

    @classmethod
    def fit(cls, samples: ManifoldSamples | Tensor, values: Tensor, lengthscale: float | None = None,
            noise: float = 1e-8, periodic: Tensor | bool | None = None) -> ValueField:
        """Fit to ``values (N,)`` at the samples' ``q (N, n)`` (a :class:`~torch_manifold.ManifoldSamples` or a
        tensor). ``lengthscale``: default twice the samples' spacing (``settings["step"]``, else the median distance
        to the nearest other sample); ``noise``: relative jitter of the kernel matrix; ``periodic``: joints that wrap
        (default: the samples' own ``settings["periodic"]``, none for a tensor)."""
        q = samples.q if isinstance(samples, ManifoldSamples) else torch.as_tensor(samples)
        if isinstance(samples, ManifoldSamples) and periodic is None:
            periodic = samples.settings.get("periodic")
        mask = _mask(periodic, q)
        v = torch.as_tensor(values, dtype=q.dtype, device=q.device)
        if q.dim() != 2 or q.shape[0] == 0 or v.shape != (q.shape[0],):
            raise ManifoldError(f"ValueField.fit needs samples (N, n) with N >= 1 and values (N,), got "
                                f"{tuple(q.shape)} and {tuple(v.shape)}")
        check_finite(q, "samples")
        check_finite(v, "values")
        ell = check_positive(lengthscale, "lengthscale") if lengthscale is not None else _spacing(samples, q, mask)
        mean, scale = float(v.mean()), max(float(v.var(unbiased=False)), 1e-300) if q.shape[0] > 1 else 1.0
        K = scale * _kernel(q, q, mask, ell)
        K = K + check_positive(noise, "noise") * scale * torch.eye(q.shape[0], dtype=q.dtype, device=q.device)
        L = torch.linalg.cholesky(K)
        alpha = torch.cholesky_solve((v - mean)[:, None], L)[:, 0]
        return cls(q.clone(), alpha, L, mean, scale, ell, mask)

    def query(self, q: Tensor) -> ValueQuery:
        """Predicted value, its gradient and the predictive variance at ``q: (B, n)``."""
        x = torch.as_tensor(q, dtype=self.X.dtype, device=self.X.device)
        if x.dim() != 2 or x.shape[-1] != self.X.shape[-1]:
            raise ManifoldError(f"q must have shape (B, {self.X.shape[-1]}), got {tuple(x.shape)}")
        d = wrap_difference(x[:, None, :] - self.X[None, :, :], self.periodic)  # (B, N, n)
        k = self.scale * torch.exp(-0.5 * (d * d).sum(-1) / self.lengthscale ** 2)  # (B, N)
        value = self.mean + k @ self.alpha
        gradient = -((k * self.alpha)[:, :, None] * d).sum(1) / self.lengthscale ** 2
        w = torch.cholesky_solve(k.mT, self.L)  # (N, B)
        variance = (self.scale - (k * w.mT).sum(-1)).clamp_min(0.0)
        return ValueQuery(value, gradient, variance)

    def forward(self, q: Tensor) -> Tensor:
        """The predicted value ``(B,)`` (a criterion of the shape ``optimize_on_manifold`` takes)."""
        return self.query(q).value


def _kernel(a: Tensor, b: Tensor, periodic: Tensor, ell: float) -> Tensor:
    d = wrap_difference(a[:, None, :] - b[None, :, :], periodic)
    return torch.exp(-0.5 * (d * d).sum(-1) / ell ** 2)


def _mask(periodic, q: Tensor) -> Tensor:
    n = q.shape[-1]
    if periodic is None or isinstance(periodic, bool):
        return torch.full((n,), bool(periodic), dtype=torch.bool, device=q.device)
    mask = torch.as_tensor(periodic, dtype=torch.bool, device=q.device)
    if mask.shape != (n,):
        raise ManifoldError(f"periodic must be a bool or have shape ({n},), got {tuple(mask.shape)}")
    return mask


def _spacing(samples, q: Tensor, mask: Tensor) -> float:
    step = samples.settings.get("step") if isinstance(samples, ManifoldSamples) else None
    if step is not None:
        return 2.0 * float(step)
    if q.shape[0] < 2:
        return 1.0
    d = wrap_difference(q[:, None, :] - q[None, :, :], mask).norm(dim=-1)
    d = d + torch.diag(torch.full((q.shape[0],), torch.inf, dtype=q.dtype, device=q.device))
    return 2.0 * float(d.amin(1).median())
