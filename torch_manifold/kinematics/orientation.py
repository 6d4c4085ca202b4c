"""Orientation error ``e = log(R R*^T)`` and its Jacobian ``J_l^{-1}(e) J_omega`` in few ops.

The same quantities as :func:`torch_manifold.so3.log` and
:func:`torch_manifold.so3.left_jacobian_inverse`, fused for the task-map hot path: the target
rotation comes from its unit quaternion by one GEMM of the quaternion's outer product, the
trace and the skew part of ``R R*^T`` by another, and the near-``pi`` branch reads the axis
from the symmetric part (as ``so3.log`` does) without index gathers. Out of place and branch
free, so ``torch.func`` transforms and double backward work.
"""
from __future__ import annotations

import torch

Tensor = torch.Tensor

_SMALL = 1e-4  # rotation angle below which series expansions are used (as in so3)
_NEAR_PI_COS = -0.9  # below this cos(theta) the axis comes from the symmetric part


def _constants(dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
    """``quat_outer (16, 9)``: ``vec(q q^T) -> vec(R(q)^T)`` for unit ``q = (w, x, y, z)``;
    ``vee_trace (9, 4)``: ``vec(M) -> (M32 - M23, M13 - M31, M21 - M12, tr M)``;
    ``hat (3, 9)``: ``e -> vec([e]x)``."""
    Q = torch.zeros(4, 4, 3, 3, dtype=torch.float64)
    w, x, y, z = range(4)
    # R(q) for a unit quaternion, every entry homogeneous quadratic in q
    entries = {
        (0, 0): [(w, w, 1), (x, x, 1), (y, y, -1), (z, z, -1)],
        (0, 1): [(x, y, 2), (w, z, -2)], (0, 2): [(x, z, 2), (w, y, 2)],
        (1, 0): [(x, y, 2), (w, z, 2)], (1, 1): [(w, w, 1), (x, x, -1), (y, y, 1), (z, z, -1)],
        (1, 2): [(y, z, 2), (w, x, -2)], (2, 0): [(x, z, 2), (w, y, -2)],
        (2, 1): [(y, z, 2), (w, x, 2)], (2, 2): [(w, w, 1), (x, x, -1), (y, y, -1), (z, z, 1)],
    }
    for (r, c), terms in entries.items():
        for a, b, coef in terms:
            Q[a, b, c, r] += coef  # transposed: column-major R, i.e. R^T row-major
    quat_outer = Q.reshape(16, 9)
    V = torch.zeros(3, 3, 4, dtype=torch.float64)
    V[2, 1, 0], V[1, 2, 0] = 1, -1
    V[0, 2, 1], V[2, 0, 1] = 1, -1
    V[1, 0, 2], V[0, 1, 2] = 1, -1
    V[0, 0, 3] = V[1, 1, 3] = V[2, 2, 3] = 1
    H = torch.zeros(3, 3, 3, dtype=torch.float64)
    H[0, 2, 1], H[0, 1, 2] = 1, -1
    H[1, 0, 2], H[1, 2, 0] = 1, -1
    H[2, 1, 0], H[2, 0, 1] = 1, -1
    return tuple(t.to(dtype=dtype, device=device) for t in (quat_outer, V.reshape(9, 4), H.reshape(3, 9)))


class OrientationError(torch.nn.Module):
    """``forward(R, quat_star, J_omega=None)`` -> ``e (B, 3)`` and, with ``J_omega``, ``J (B, 3, n)``.

    Args of forward:
        R: ``(B, 3, 3)`` current rotations.
        quat_star: ``(B or 1, 4)`` unit target quaternions ``(w, x, y, z)`` (already normalised).
        J_omega: ``(B, 3, n)`` world-frame angular Jacobian of ``R``.

    ``e = log(R R*^T)`` (world-frame rotation vector), ``J = J_l^{-1}(e) J_omega``.
    Constants are buffers, so the module follows ``.to(device, dtype)``.
    """

    def __init__(self, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        quat_outer, vee_trace, hat = _constants(dtype, torch.device("cpu"))
        self.register_buffer("_quat_outer", quat_outer)
        self.register_buffer("_vee_trace", vee_trace)
        self.register_buffer("_hat", hat)
        self.register_buffer("_eye", torch.eye(3, dtype=dtype).reshape(9))
        self.register_buffer("_arange", torch.arange(3))

    def target_rotation(self, quat: Tensor) -> Tensor:
        """``R(q)`` of unit quaternions ``(B, 4)`` -> ``(B, 3, 3)``."""
        outer = (quat.unsqueeze(-1) * quat.unsqueeze(-2)).reshape(-1, 16)
        return (outer @ self._quat_outer).view(-1, 3, 3).transpose(-1, -2)

    def forward(self, R: Tensor, quat_star: Tensor, J_omega: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        outer = (quat_star.unsqueeze(-1) * quat_star.unsqueeze(-2)).reshape(-1, 16)
        R_star_t = (outer @ self._quat_outer).view(-1, 3, 3)  # R*^T
        if R_star_t.shape[0] != R.shape[0]:
            R_star_t = R_star_t.expand(R.shape[0], 3, 3)
        M = torch.bmm(R, R_star_t)
        flat = M.reshape(-1, 9)
        vt = flat @ self._vee_trace  # (B, 4): 2 sin(theta) u and the trace
        vee, tr = vt[:, :3], vt[:, 3:]
        cos = ((tr - 1) * 0.5).clamp(-1.0, 1.0)
        sin = 0.5 * vee.norm(dim=-1, keepdim=True)
        theta = torch.atan2(sin, cos)
        small = theta < _SMALL
        near_pi = cos < _NEAR_PI_COS
        sin_safe = torch.where(small | near_pi, torch.ones_like(sin), sin)
        scale = torch.where(small, 0.5 + theta * theta / 12, theta / (2 * sin_safe))
        e = scale * vee
        # near pi: (M + M^T)/2 - cos I = (1 - cos) u u^T; take its row with the largest diagonal
        S = 0.5 * (flat + M.transpose(-1, -2).reshape(-1, 9)) - cos * self._eye  # (B, 9)
        S = S.view(-1, 3, 3)
        diag = torch.diagonal(S, dim1=-2, dim2=-1)
        pick = (self._arange == diag.argmax(-1, keepdim=True)).to(S.dtype)  # one-hot, no gather
        u = (pick.unsqueeze(-2) @ S).squeeze(-2)
        u = u * torch.where((u * vee).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(u.dtype)
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-300)
        e = torch.where(near_pi, theta * u, e)
        if J_omega is None:
            return e, None
        # J_l^{-1}(e) = I - K/2 + c K^2 with K = [e]x, c = (1 - (t/2) cot(t/2)) / t^2
        half = 0.5 * theta
        t2_safe = torch.where(small, torch.ones_like(theta), theta * theta)
        c = torch.where(small, 1.0 / 12 + theta * theta / 720,
                        (1 - half * torch.cos(half) / torch.sin(half).clamp_min(1e-300)) / t2_safe)
        K = (e @ self._hat).view(-1, 3, 3)
        KJ = torch.bmm(K, J_omega)
        return e, torch.addcmul(J_omega.add(KJ, alpha=-0.5), c.unsqueeze(-1), torch.bmm(K, KJ))
