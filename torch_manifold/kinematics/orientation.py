"""Orientation error ``e = log(R R*^T)`` and its Jacobian ``J_l^{-1}(e) J_omega`` in few ops.

The same quantities as :func:`torch_manifold.so3.log` and the inverse left Jacobian of SO(3)
``J_l^{-1}(e) = I - [e]x / 2 + c(theta) [e]x^2``, fused for the task-map hot path: the target
rotation comes from its unit quaternion by one GEMM of the quaternion's outer product, the
trace and the skew part of ``R R*^T`` by another, and the near-``pi`` branch reads the axis
from the symmetric part (as ``so3.log`` does) without index gathers. Out of place and branch
free, so ``torch.func`` transforms and double backward work.
"""
from __future__ import annotations

import math

import torch

Tensor = torch.Tensor

_SMALL = 1e-4  # rotation angle below which series expansions are used (as in so3)
_NEAR_PI_COS = -0.9  # below this cos(theta) the axis comes from the symmetric part


def _constants() -> tuple[Tensor, Tensor, Tensor]:
    """float64 ``quat_outer (16, 9)``: ``vec(q q^T) -> vec(R(q)^T)`` for unit ``q = (w, x, y, z)``;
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
    return quat_outer, V.reshape(9, 4), H.reshape(3, 9)


class OrientationError(torch.nn.Module):
    """``forward(R, quat_star, J_omega=None)`` -> ``e (B, 3)`` and, with ``J_omega``, ``J (B, 3, n)``.

    Args of forward:
        R: ``(B, 3, 3)`` current rotations.
        quat_star: ``(B or 1, 4)`` unit target quaternions ``(w, x, y, z)`` (already normalised).
        J_omega: ``(B, 3, n)`` world-frame angular Jacobian of ``R``.

    ``e = log(R R*^T)`` (world-frame rotation vector), ``J = J_l^{-1}(e) J_omega``.
    Constants are buffers, so the module follows ``.to(device, dtype)``.
    """

    _quat_outer: Tensor
    _vee_trace: Tensor
    _hat: Tensor
    _eye: Tensor
    _arange: Tensor

    def __init__(self, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        quat_outer, vee_trace, hat = _constants()
        self.register_buffer("_quat_outer", quat_outer.to(dtype))
        self.register_buffer("_vee_trace", vee_trace.to(dtype))
        self.register_buffer("_hat", hat.to(dtype))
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


# ---------------------------------------------------------------------------------------------
# Fused end-pose error: the hot path of ChainTask's "pose" and "orientation" kinds
# ---------------------------------------------------------------------------------------------

_FAST_MIN_COS = -0.9  # the fused path handles cos(theta) >= this (theta <= 2.69); others take OrientationError
_SERIES_TERMS = 26  # c(theta) series terms: the ratio is (theta / 2 pi)^2 <= 0.184 there, so 26 terms are exact


def _c_series() -> list[float]:
    """Taylor coefficients ``a_j`` of ``c(t) = (1 - (t/2) cot(t/2)) / t^2 = sum_j a_j t^(2j)``.

    ``a_j = |B_(2j+2)| / (2j+2)!`` (Bernoulli numbers), all positive, so the sum has no
    cancellation.
    """
    from fractions import Fraction
    from math import comb, factorial

    count = 2 * _SERIES_TERMS + 3
    B = [Fraction(1)]
    for n in range(1, count):
        B.append(-sum((comb(n + 1, k) * B[k] for k in range(n)), Fraction(0)) / (n + 1))
    return [float(abs(B[2 * j + 2]) / factorial(2 * j + 2)) for j in range(_SERIES_TERMS)]


def _maybe_below(x: Tensor, bound: float) -> bool:
    """Whether some entry of ``x`` is below ``bound``; True under ``torch.func.vmap`` (where it cannot be read)."""
    try:
        low = x.min()  # (one reduction and a read: cheaper than any() and bool())
        return float(low.detach() if low.requires_grad else low) < bound
    except RuntimeError:  # batched tensors (and empty ones) cannot be read
        return True


class EndPoseError(torch.nn.Module):
    """End-link error ``[p - p*, log(R R*^T)]`` (``with_position``) or ``log(R R*^T)`` in few ops.

    For ``cos(theta) >= -0.9`` (every pose but those within 0.45 rad of a half turn from the
    target), a target is folded into one linear map of the flattened end pose (:meth:`prepare`):
    ``T.view(B, 16) @ L + o = [p - p*, sin(theta) u, cos(theta)]``, the entries of ``R R*^T``
    that the error needs. Then ``theta = atan2``, ``e = sin(theta) u / sinc(theta)`` and
    ``J_l^{-1}(e) = h cot h I - K / 2 + c(theta) e e^T`` (``h = theta / 2``, ``K = [e]x``), with
    ``c`` from its power series, so nothing branches on small angles. The position rows and
    ``J_l^{-1}(e)`` form one block-diagonal ``(6, 6)`` matrix that multiplies the geometric
    Jacobian in a single ``bmm``.

    A batch with a row beyond that range, or traced under ``torch.func`` (where the range cannot
    be tested), goes through :class:`OrientationError` (same values, branch-free near ``pi``).

    :meth:`prepare` caches the map of the last few target tensors (by identity and version), so a
    solver that passes the same target every iteration builds it once.
    """

    _L_quat: Tensor
    _L_const: Tensor
    _target_map: Tensor
    _offset: Tensor
    _A_const: Tensor
    _A_map: Tensor
    _c0: Tensor
    _c_rest: Tensor

    def __init__(self, with_position: bool, dtype: torch.dtype = torch.float64) -> None:
        super().__init__()
        self.with_position = with_position
        self.orientation = OrientationError(dtype)
        P = 3 if with_position else 0
        cols = P + 4
        self._cols = cols
        d = 3 + P  # rows of the error block
        # rotation R(q) of a unit quaternion from vec(q q^T): (16, 9) row-major
        quat_outer, _, hat = _constants()
        rot = quat_outer.view(16, 3, 3).transpose(1, 2).reshape(16, 9)
        # G[(b, k), (a, k'), col]: coefficient of R*_bk R_ak' in column col (only k == k')
        G = torch.zeros(3, 3, 4, 4, cols, dtype=torch.float64)
        vee = ((2, 1), (0, 2), (1, 0))  # vee_i = (M_ab - M_ba) / 2 with M = R R*^T, M_ab = sum_k R_ak R*_bk
        for i, (a, b) in enumerate(vee):
            for k in range(3):
                G[b, k, a, k, P + i] += 0.5
                G[a, k, b, k, P + i] -= 0.5
        for a in range(3):
            for k in range(3):
                G[a, k, a, k, P + 3] += 0.5  # cos(theta) = (tr M - 1) / 2
        const = torch.zeros(4, 4, cols, dtype=torch.float64)
        for i in range(P):
            const[i, 3, i] = 1.0  # p
        target_map = torch.zeros(P + 4, cols, dtype=torch.float64)
        for i in range(P):
            target_map[i, i] = -1.0  # - p*
        offset = torch.zeros(cols, dtype=torch.float64)
        offset[P + 3] = -0.5
        # A = blockdiag(I_P, J_l^{-1}(e)) from f = [2 h cot h, e, vec(c e e^T)]: (13, d * d)
        A_const = torch.zeros(d, d, dtype=torch.float64)
        A_const[:P, :P] = torch.eye(P, dtype=torch.float64)
        A_map = torch.zeros(13, d, d, dtype=torch.float64)
        for i in range(3):
            A_map[0, P + i, P + i] = 0.5
        A_map[1:4, P:, P:] = -0.5 * hat.view(3, 3, 3)
        for i in range(3):
            for j in range(3):
                A_map[4 + 3 * i + j, P + i, P + j] = 1.0
        series = torch.tensor(_c_series(), dtype=torch.float64)
        buffers = {
            "_L_quat": rot @ G.reshape(9, 16 * cols),  # (16, 16 cols): vec(q q^T) -> L
            "_L_const": const.reshape(16 * cols),
            "_target_map": target_map,
            "_offset": offset,
            "_A_const": A_const.reshape(d * d),
            "_A_map": A_map.reshape(13, d * d),
            "_c0": series[:1],
            "_c_rest": series[1:].unsqueeze(-1),  # (K - 1, 1)
        }
        for name, value in buffers.items():
            self.register_buffer(name, value.to(dtype), persistent=False)
        self._cache: dict[int, tuple[Tensor, int, Tensor, Tensor]] = {}

    def _apply(self, fn, *args, **kwargs):
        self._cache = {}
        return super()._apply(fn, *args, **kwargs)

    def prepare(self, target: Tensor) -> tuple[Tensor, Tensor]:
        """Linear map of validated targets ``(Bt, 7)`` (pose) or ``(Bt, 4)`` (orientation).

        Returns ``L: (16, cols)`` and ``o: (1, cols)`` for one target, else ``(Bt, 16, cols)`` and
        ``(Bt, cols)``, with ``cols = 7`` (pose) or ``4``.
        """
        key = id(target)
        version = None
        if not target.requires_grad:
            try:
                version = target._version
            except RuntimeError:  # inference tensors and functorch wrappers have none
                version = None
        if version is not None:
            hit = self._cache.get(key)
            if hit is not None and hit[0] is target and hit[1] == version:
                return hit[2], hit[3]
        quat = target[:, -4:]
        outer = (quat.unsqueeze(-1) * quat.unsqueeze(-2)).reshape(-1, 16)
        L = torch.addmm(self._L_const, outer, self._L_quat).view(-1, 16, self._cols)
        off = torch.addmm(self._offset, target, self._target_map)
        if L.shape[0] == 1:
            L = L[0]
        if version is not None:
            if len(self._cache) >= 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = (target, version, L, off)
        return L, off

    def forward(self, T: Tensor, target: Tensor, J: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """Error ``(B, 6)`` (pose) or ``(B, 3)`` and, given the geometric Jacobian ``J: (B, 6, n)``, its Jacobian.

        Args:
            T: ``(B, 4, 4)`` end poses.
            target: ``(1 or B, 7)`` pose targets ``[p*, q*]`` or ``(1 or B, 4)`` quaternions, unit
                quaternions (as ``ChainTask.check_target`` returns them).
            J: ``(B, 6, n)`` world-frame geometric Jacobian (rows: linear, angular).
        """
        B = T.shape[0]
        L, off = self.prepare(target)
        flat = T.reshape(B, 16)
        if L.dim() == 2:
            y = torch.addmm(off, flat, L)
        else:
            y = torch.baddbmm(off.unsqueeze(1), flat.unsqueeze(1), L).view(B, self._cols)
        P = self._cols - 4
        if P:
            dp, sin_u, cos = y.split_with_sizes((P, 3, 1), -1)
        else:
            sin_u, cos = y.split_with_sizes((3, 1), -1)
        if _maybe_below(cos, _FAST_MIN_COS):
            return self._general(T, target, J)
        theta = torch.atan2(torch.linalg.vector_norm(sin_u, dim=-1, keepdim=True), cos)
        sinc = torch.sinc(theta * (1.0 / math.pi))  # sin(theta) / theta, >= 0.16 here
        e = sin_u / sinc
        r = torch.cat((dp, e), -1) if P else e
        if J is None:
            return r, None
        two_h_cot_h = (cos + 1) / sinc
        powers = (theta * theta).expand(B, _SERIES_TERMS - 1).cumprod(-1)  # theta^2 .. theta^(2K - 2), no pow
        c = torch.addmm(self._c0, powers, self._c_rest)
        outer = ((c * e).unsqueeze(-1) * e.unsqueeze(-2)).view(B, 9)
        A = torch.addmm(self._A_const, torch.cat((two_h_cot_h, e, outer), -1), self._A_map)
        d = 3 + P
        Jout = torch.bmm(A.view(B, d, d), J if P else J[:, 3:])
        return r, Jout

    def _general(self, T: Tensor, target: Tensor, J: Tensor | None) -> tuple[Tensor, Tensor | None]:
        e, Je = self.orientation(T[:, :3, :3], target[:, -4:], None if J is None else J[:, 3:])
        if not self.with_position:
            return e, Je
        r = torch.cat((T[:, :3, 3] - target[:, :3], e), -1)
        return r, None if J is None else torch.cat((J[:, :3], Je), -2)
