"""SO(3) helpers of the orientation targets and values: ``log``, and quaternion conversions.

Batched over leading dimensions and out of place (safe under ``torch.func`` transforms and double
backward). ``log`` is valid on the whole of SO(3), reading the axis from the symmetric part near
``pi``. The task error's fused log and inverse left Jacobian live in
:mod:`torch_manifold.kinematics.orientation`.

``hat``, ``exp`` and ``left_jacobian_inverse`` are deprecated (nothing in the library uses them; they
are kept for one release and warn on use).
"""
from __future__ import annotations

import warnings

import torch

Tensor = torch.Tensor

_SMALL = 1e-4  # below this rotation angle the series expansions are used


def log(R: Tensor) -> Tensor:
    """Rotation vector of ``R: (..., 3, 3)`` -> ``(..., 3)``, valid on the whole of SO(3).

    Near ``theta = pi`` the axis is read from the symmetric part of ``R`` instead of the
    (vanishing) skew part, so the result stays accurate there too.
    """
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos = ((tr - 1) / 2).clamp(-1.0, 1.0)
    vee = torch.stack((R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]), -1)
    sin = 0.5 * vee.norm(dim=-1)
    theta = torch.atan2(sin, cos)
    small = theta < _SMALL
    near_pi = cos < -0.9
    # generic and small-angle branches: w = theta / (2 sin theta) * vee
    sin_safe = torch.where(small | near_pi, torch.ones_like(sin), sin)
    scale = torch.where(small, 0.5 + theta * theta / 12, theta / (2 * sin_safe))
    w_generic = scale.unsqueeze(-1) * vee
    # near pi: R + R^T = 2 cos I + 2 (1 - cos) u u^T; use the column with the largest diagonal
    S = 0.5 * (R + R.transpose(-1, -2))
    one_m_cos = torch.where(near_pi, 1 - cos, torch.ones_like(cos)).unsqueeze(-1)
    diag = torch.diagonal(S, dim1=-2, dim2=-1)
    uu = (diag - cos.unsqueeze(-1)) / one_m_cos  # u_i^2
    k = uu.argmax(-1, keepdim=True)
    col = torch.gather(S, -1, k.unsqueeze(-2).expand(*S.shape[:-1], 1)).squeeze(-1)
    # indicator of column k; one_hot would call .item() and break torch.func.vmap
    e_k = (torch.arange(3, device=R.device) == k).to(R.dtype)
    col = col - cos.unsqueeze(-1) * e_k
    u = col / col.norm(dim=-1, keepdim=True).clamp_min(1e-300)
    sign = torch.where((u * vee).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(R.dtype)
    w_pi = sign * u * theta.unsqueeze(-1)
    return torch.where(near_pi.unsqueeze(-1), w_pi, w_generic)


def from_quaternion(quat: Tensor) -> Tensor:
    """Rotation matrices from quaternions ``(..., 4)`` in ``(w, x, y, z)`` order (normalised first)."""
    q = quat / quat.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        (
            torch.stack((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)), -1),
            torch.stack((2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)), -1),
            torch.stack((2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)), -1),
        ),
        -2,
    )


def to_quaternion(R: Tensor) -> Tensor:
    """Unit quaternions ``(..., 4)`` in ``(w, x, y, z)`` order with ``w >= 0`` from ``R: (..., 3, 3)``."""
    w = log(R)
    theta = w.norm(dim=-1, keepdim=True)
    half = theta / 2
    small = theta < _SMALL
    theta_safe = torch.where(small, torch.ones_like(theta), theta)
    s = torch.where(small, 0.5 - theta * theta / 48, torch.sin(half) / theta_safe)
    quat = torch.cat((torch.cos(half), s * w), -1)
    return torch.where(quat[..., :1] < 0, -quat, quat)


# ---------------------------------------------------------------- deprecated (one release)
def _hat(w: Tensor) -> Tensor:
    """Skew matrix ``[w]x`` of ``w: (..., 3)`` -> ``(..., 3, 3)``."""
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        (torch.stack((o, -z, y), -1), torch.stack((z, o, -x), -1), torch.stack((-y, x, o), -1)), -2
    )


def _exp(w: Tensor) -> Tensor:
    """Rotation matrix ``exp([w]x)`` for rotation vectors ``w: (..., 3)`` -> ``(..., 3, 3)``."""
    theta2 = (w * w).sum(-1, keepdim=True).unsqueeze(-1)
    small = theta2 < _SMALL**2
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2_safe)
    K = _hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(K.shape)
    return eye + a * K + b * (K @ K)


def _left_jacobian_inverse(w: Tensor) -> Tensor:
    """Inverse left Jacobian of SO(3) at ``w: (..., 3)`` -> ``(..., 3, 3)``.

    For ``e(q) = log(R(q) R*^T)`` and world-frame angular velocity ``omega``,
    ``de/dt = J_l^{-1}(e) omega``.
    """
    theta2 = (w * w).sum(-1, keepdim=True).unsqueeze(-1)
    small = theta2 < _SMALL**2
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    half = theta / 2
    # c = 1/theta^2 - (1 + cos theta) / (2 theta sin theta) = (1 - half cot half) / theta^2
    cot_half = torch.cos(half) / torch.sin(half).clamp_min(1e-300)
    c = torch.where(small, 1.0 / 12 + theta2 / 720, (1 - half * cot_half) / theta2_safe)
    K = _hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(K.shape)
    return eye - 0.5 * K + c * (K @ K)


_DEPRECATED = {"hat": _hat, "exp": _exp, "left_jacobian_inverse": _left_jacobian_inverse}


def __getattr__(name: str):
    if name in _DEPRECATED:
        warnings.warn(f"torch_manifold.so3.{name} is deprecated and will be removed in the next release",
                      DeprecationWarning, stacklevel=2)
        return _DEPRECATED[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["log", "from_quaternion", "to_quaternion"]
