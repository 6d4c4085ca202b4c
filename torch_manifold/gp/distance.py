"""The kernel inversion: from the GP value ``phi`` to a distance ``d`` and its sensitivities.

Single-scale (the paper, after Le Gentil et al.'s GPDF): an SE kernel of length-scale ``l`` decays as
``phi ~ exp(-d^2 / (2 l^2))``, so ``d^2 = -2 l^2 log phi``.

Two-scale: near a curved manifold ``phi ~ exp(-d^2 / (2 l^2)) c(q)`` with a curvature factor ``c`` that does
not depend on ``l``; a second field ``phi_2`` of length-scale ``l_2 > l`` on the same samples cancels it:
``d^2 = 2 C (log phi_2 - log phi)`` with ``C = 1 / (1 / l^2 - 1 / l_2^2)``. The single-scale rule is the
same formula with ``C = l^2`` and no second field, so :func:`invert` implements both.

Guards, decided once in a :class:`DistanceRule` (never NaN, also under autograd):

* ``phi <= phi_floor = exp(-cap^2 / (2 l^2))`` (far field, or a negative lobe of ``alpha``), or, two-scale,
  ``phi_2`` at its own floor or ``d^2 >= cap^2``: ``d = cap`` with zero sensitivities (the *far* mask);
* ``d^2 <= 0`` (``phi >= 1`` on the manifold): ``d = 0`` with zero sensitivities (the sub-gradient there).

Every query path (batched, single ``(n,)``, autograd, ``torch.func``) goes through :func:`invert`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch

Tensor = torch.Tensor


def phi_floor(lengthscale: float, cap: float) -> float:
    """``exp(-cap^2 / (2 l^2))``: the value of ``phi`` at which the single-scale distance reaches ``cap``."""
    return math.exp(-0.5 * (cap / lengthscale) ** 2)


class DistanceRule(NamedTuple):
    """Constants of the inversion, computed once per model and query dtype/device.

    Floats: ``cap`` (the distance cap), ``scale`` (``C``; ``l^2`` single-scale), ``floor`` (``phi``'s floor),
    ``floor2`` (``phi_2``'s floor; ``None`` single-scale). The 0-d tensors in the query dtype (``constants``:
    ``phi`` clamp ``floor / 2``, which puts every row at or below the floor strictly beyond the cap; ``-2 C``;
    ``cap^2``; ``cap``; ``0``; ``inf``; ``-C``; ``floor2``; ``2 C``; ``C``) keep :func:`invert` free of
    per-call scalar conversions.
    """

    cap: float
    scale: float
    floor: float
    floor2: float | None
    constants: tuple[Tensor, ...]

    @classmethod
    def single(cls, lengthscale: float, cap: float, dtype: torch.dtype = torch.float64,
               device: torch.device | str = "cpu") -> DistanceRule:
        """The paper's inversion ``d = sqrt(max(0, -2 l^2 log phi))``."""
        return cls._build(cap, lengthscale**2, phi_floor(lengthscale, cap), None, dtype, device)

    @classmethod
    def two_scale(cls, lengthscale: float, second_lengthscale: float, cap: float, dtype: torch.dtype = torch.float64,
                  device: torch.device | str = "cpu") -> DistanceRule:
        """The curvature-corrected inversion of two fields (``l_2 > l``)."""
        scale = 1.0 / (1.0 / lengthscale**2 - 1.0 / second_lengthscale**2)
        floor2 = phi_floor(second_lengthscale, cap)
        return cls._build(cap, scale, phi_floor(lengthscale, cap), floor2, dtype, device)

    @classmethod
    def _build(cls, cap: float, scale: float, floor: float, floor2: float | None, dtype: torch.dtype,
               device: torch.device | str) -> DistanceRule:
        values = [0.5 * floor, -2.0 * scale, cap * cap, cap, 0.0, math.inf, -scale]
        if floor2 is not None:
            values += [floor2, 2.0 * scale, scale]
        constants = tuple(torch.tensor(v, dtype=dtype, device=device) for v in values)
        return cls(cap, scale, floor, floor2, constants)


class Inversion(NamedTuple):
    """``distance (B,)`` and its sensitivities ``dd/dphi (B,)``, ``dd/dphi_2 (B,)`` (``None`` single-scale)."""

    distance: Tensor
    slope: Tensor
    slope2: Tensor | None

    def gradient(self, grad: Tensor, grad2: Tensor | None = None) -> Tensor:
        """``grad d (B, n)`` from ``grad phi (B, n)`` (and ``grad phi_2`` for the two-scale rule)."""
        batched = self.slope.dim() > 0
        out = grad * (self.slope.unsqueeze(-1) if batched else self.slope)
        if self.slope2 is not None and grad2 is not None:
            out = out + grad2 * (self.slope2.unsqueeze(-1) if batched else self.slope2)
        return out


def invert(rule: DistanceRule, phi: Tensor, phi2: Tensor | None = None) -> Inversion:
    """``d = sqrt(2 C (log phi_2 - log phi))`` (single-scale: ``phi2=None``, ``C = l^2``) with the guards.

    ``phi, phi2: (B,)`` (or 0-d) in the dtype of ``rule``'s constants. Differentiable in ``phi``/``phi2`` with
    finite derivatives of every order: the logs see ``phi`` clamped away from 0, and rows off the live band
    ``0 < d^2 < cap^2`` take the square root of ``inf`` (value replaced by ``0`` or ``cap``, derivatives
    ``0``), never of 0.
    """
    guard, log_scale, cap_sq, cap, zero, inf, neg_scale = rule.constants[:7]
    p = phi.clamp_min(guard)
    s = p.log().mul_(log_scale)
    p2 = None
    if phi2 is not None:
        floor2, log_scale2, scale = rule.constants[7:]
        p2 = phi2.clamp_min(floor2)
        s = torch.where(phi2 > floor2, s + p2.log().mul_(log_scale2), inf)
    on = s > zero
    root = torch.where(on & (s < cap_sq), s, inf).sqrt()
    d = torch.where(on, root.clamp_max(cap), zero)
    slope = neg_scale / (p * root)
    slope2 = None if p2 is None else scale / (p2 * root)
    return Inversion(d, slope, slope2)


def squared_distance_slope(rule: DistanceRule, phi: Tensor) -> Tensor:
    """``d(d^2)/dphi = -2 C / phi`` of the single-scale rule, with ``phi`` clamped to ``[floor, 1]``: ``(B,)``.

    Finite on the manifold (where ``dd/dphi`` is not); the delta method of
    :func:`~torch_manifold.gp.diagnostics.distance_variance` uses it.
    """
    return (-2.0 * rule.scale) / phi.clamp(min=rule.floor, max=1.0)
