"""The end-link task error of one configuration in plain Python/numpy: the small-batch twin of ``ChainTask._error``.

Same residuals and Jacobians as the torch path (see :mod:`torch_manifold.tasks.chain` for every
kind), written for one pose at a time, where a handful of float operations in Python cost less
than launching torch kernels:

* orientation: ``e = log(R R*^T)`` (the axis read from the symmetric part when ``cos(theta) < -0.9``,
  as :class:`~torch_manifold.kinematics.orientation.OrientationError` does) and
  ``J_l^{-1}(e) = h cot h I - [e]x / 2 + c(theta) e e^T`` with ``h = theta / 2``;
* axis: the rotation vector of the shortest rotation from ``d`` to ``a = R u`` in the basis
  ``(b1, b2)`` of the plane perpendicular to ``d``; its Jacobian row ``i`` is
  ``G_i J_omega`` with ``G_i = a x (g (b_i x d) + g' (b_i . (d x a)) d)`` (from
  ``d a / d q_j = omega_j x a``).

Every kind is written as ``r (m,)`` and a matrix ``A (m, 6)`` with ``J_r = A J`` for the geometric
Jacobian ``J (6, n)`` (rows ``[linear; angular]``): the identity on the position rows, ``J_l^{-1}(e)``
or ``G`` on the angular columns of the others.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ManifoldError
from .kinds import EndKind, resolve_kind

_SMALL = 1e-4  # angles below which series expansions are used (as in the torch path)
_NEAR_PI_COS = -0.9  # below this cos(theta) the rotation axis comes from the symmetric part


def orientation_error(m: Sequence[float]) -> tuple[list[float], list[float]]:
    """``e = log(M)`` (3 floats) and ``J_l^{-1}(e)`` row-major (9 floats) of ``M = R R*^T`` given row-major."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    vx, vy, vz = m21 - m12, m02 - m20, m10 - m01  # 2 sin(theta) u
    cos = min(1.0, max(-1.0, 0.5 * (m00 + m11 + m22 - 1.0)))
    sin = 0.5 * math.sqrt(vx * vx + vy * vy + vz * vz)
    theta = math.atan2(sin, cos)
    if cos >= _NEAR_PI_COS:
        scale = 0.5 * theta / sin if sin > 0.0 else 0.5
        ex, ey, ez = scale * vx, scale * vy, scale * vz
    else:  # near pi: (M + M^T)/2 - cos I = (1 - cos) u u^T; its row with the largest diagonal is along u
        sym = ((m00 - cos, 0.5 * (m01 + m10), 0.5 * (m02 + m20)),
               (0.5 * (m01 + m10), m11 - cos, 0.5 * (m12 + m21)),
               (0.5 * (m02 + m20), 0.5 * (m12 + m21), m22 - cos))
        k = 0
        for i in (1, 2):
            if sym[i][i] > sym[k][k]:
                k = i
        ux, uy, uz = sym[k]
        norm = max(math.sqrt(ux * ux + uy * uy + uz * uz), 1e-300)
        scale = theta / norm if ux * vx + uy * vy + uz * vz >= 0.0 else -theta / norm
        ex, ey, ez = scale * ux, scale * uy, scale * uz
    # J_l^{-1}(e) = h cot h I - [e]x / 2 + c e e^T, h = theta / 2, c = (1 - h cot h) / theta^2
    if theta < _SMALL:
        c = 1.0 / 12 + theta * theta / 720
        hcoth = 1.0 - c * theta * theta
    else:
        half = 0.5 * theta
        hcoth = half / math.tan(half)
        c = (1.0 - hcoth) / (theta * theta)
    hx, hy, hz = 0.5 * ex, 0.5 * ey, 0.5 * ez
    cx, cy, cz = c * ex, c * ey, c * ez
    return [ex, ey, ez], [hcoth + cx * ex, cx * ey + hz, cx * ez - hy,
                          cy * ex - hz, hcoth + cy * ey, cy * ez + hx,
                          cz * ex + hy, cz * ey - hx, hcoth + cz * ez]


def orientation_errors(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`orientation_error` on arrays: ``e (B, 3)`` and ``J_l^{-1}(e) (B, 3, 3)`` of ``M = R R*^T (B, 3, 3)``.

    Written for few array operations (each costs about a microsecond at these sizes); the rows near a half
    turn (``cos(theta) < -0.9``, rare) take their axis from the scalar function.
    """
    m = M.reshape(-1, 9)
    v = m.take(_V_PLUS, 1) - m.take(_V_MINUS, 1)  # 2 sin(theta) u
    cos = np.minimum(np.maximum(0.5 * (m[:, 0] + m[:, 4] + m[:, 8] - 1.0), -1.0), 1.0)
    sin = 0.5 * np.sqrt(np.einsum("bi,bi->b", v, v))
    theta = np.arctan2(sin, cos)
    e = v * (0.5 * theta / np.maximum(sin, 1e-300))[:, None]  # sin = 0: theta = 0 (or a half turn, below)
    if cos.size and cos.min() < _NEAR_PI_COS:
        for i in np.flatnonzero(cos < _NEAR_PI_COS).tolist():
            e[i] = orientation_error(m[i].tolist())[0]
    # J_l^{-1}(e) = h cot h I - [e]x / 2 + c e e^T, h = theta / 2, c = (1 - h cot h) / theta^2
    wide = np.maximum(theta, _SMALL)  # the closed form where it holds; the series below
    hcoth = 0.5 * wide / np.tan(0.5 * wide)
    c = (1.0 - hcoth) / (wide * wide)
    if theta.size and theta.min() < _SMALL:
        small, c_series = theta < _SMALL, 1.0 / 12 + theta * theta / 720
        hcoth = np.where(small, 1.0 - c_series * theta * theta, hcoth)
        c = np.where(small, c_series, c)
    ce = c[:, None] * e
    J = ce.take(_OUTER_ROW, 1) * e.take(_OUTER_COLUMN, 1) + hcoth[:, None] * _EYE + e.take(_SKEW_FROM, 1) * _SKEW_SIGN
    return e, J.reshape(-1, 3, 3)


# flat (row-major) 3x3 indices: M21 - M12, M02 - M20, M10 - M01 is 2 sin(theta) u; the outer product e e^T; the
# identity; -[e]x / 2 (entry k is _SKEW_SIGN[k] * e[_SKEW_FROM[k]])
_V_PLUS, _V_MINUS = np.array([7, 2, 3]), np.array([5, 6, 1])
_OUTER_ROW, _OUTER_COLUMN = np.repeat(np.arange(3), 3), np.tile(np.arange(3), 3)
_EYE = np.eye(3).reshape(9)
_SKEW_FROM = np.array([0, 2, 1, 2, 0, 0, 1, 0, 0])
_SKEW_SIGN = np.array([0.0, 0.5, -0.5, -0.5, 0.0, 0.5, 0.5, -0.5, 0.0])


def _cross(u: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _dot(u: Sequence[float], v: Sequence[float]) -> float:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def perpendicular_basis(d: Sequence[float]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(b1, b2)`` spanning the plane perpendicular to unit ``d`` (the torch path's rule)."""
    helper = (0.0, 1.0, 0.0) if abs(d[0]) > 0.9 else (1.0, 0.0, 0.0)
    b1 = _cross(helper, d)
    norm = math.sqrt(_dot(b1, b1))
    b1 = (b1[0] / norm, b1[1] / norm, b1[2] / norm)
    return b1, _cross(d, b1)


def axis_error(a: Sequence[float], d: Sequence[float], b1: Sequence[float],
               b2: Sequence[float]) -> tuple[list[float], list[float]]:
    """Axis residual ``(2,)`` and ``G (2, 3)`` row-major (6 floats) with ``J_r = G J_omega``."""
    cross = _cross(d, a)
    s = math.sqrt(_dot(cross, cross))
    c = _dot(d, a)
    phi = math.atan2(s, c)
    if phi < _SMALL:
        g, dg = 1.0 + phi * phi / 6, -(1.0 / 3 + 2 * phi * phi / 15)
    else:
        s_safe = max(s, 1e-300)
        g, dg = phi / s_safe, -(s - phi * c) / s_safe**3
    k1, k2 = _dot(b1, cross), _dot(b2, cross)
    antipodal = s < 1e-12 and c < 0  # a = -d: report the angle pi along b1
    r = [math.pi * _dot(b1, b1), math.pi * _dot(b2, b1)] if antipodal else [g * k1, g * k2]
    row1 = [dg * k1 * d[i] - g * b2[i] for i in range(3)]
    row2 = [dg * k2 * d[i] + g * b1[i] for i in range(3)]
    return r, [*_cross(a, row1), *_cross(a, row2)]


@dataclass(frozen=True)
class PreparedTargets:
    """What :meth:`NumpyEndError.prepare` reads from ``Bt`` targets: per-row constants for :meth:`~NumpyEndError.row`
    and, for :meth:`~NumpyEndError.batch`, the readers ``(Bt, 4, 4)`` (orientation kinds) and ``p* (Bt, 3)``
    (position kinds)."""

    rows: list[tuple]
    readers: np.ndarray | None
    p_star: np.ndarray | None


class NumpyEndError:
    """``row(H, const) -> (r (m,), A (m, 6))`` for one end pose ``H (4, 4)``, ``batch`` for ``H (B, 4, 4)``;
    ``prepare`` reads the targets.

    Args:
        kind: a ``ChainTask`` kind (a name or an :class:`~torch_manifold.tasks.kinds.EndKind`) with an array form
            (:attr:`~torch_manifold.tasks.kinds.EndKind.arrays`; an unknown kind, or one without, raises
            :class:`~torch_manifold.errors.ManifoldError`).
        rows: the residual rows kept (``ChainTask.components`` as indices).
        tool_axis: unit tool axis ``u`` in the end-link frame (axis kinds).

    One matrix product ``H @ reader`` gives every number the error needs: ``[R R*^T, p]`` with
    ``reader = blockdiag(R*^T, 1)`` for the orientation kinds, ``[R u, p]`` with
    ``reader = [[u, 0], [0, 1]]`` for the axis kinds. ``A`` is a buffer reused by every call.
    """

    def __init__(self, kind: str | EndKind, rows: Sequence[int], tool_axis: Sequence[float]) -> None:
        end_kind = resolve_kind(kind)
        form = end_kind.arrays
        if form is None:
            raise ManifoldError(f"kind {end_kind.name!r} has no array form (its tasks run on the torch path)")
        self.end_kind, self.kind, self.rows = end_kind, end_kind.name, list(rows)
        count = self._count = len(end_kind.components)
        self._all_rows = self.rows == list(range(count))
        self._position = form.position
        self._orientation = form.angular == "log"
        self._direction = form.angular == "axis"
        P = 3 if self._position else 0
        self._A = np.zeros((count, 6))
        self._A[:P, :P] = np.eye(P)
        self._A_flat = self._A.reshape(-1)
        # the entries the orientation or axis error writes: rows P.., angular columns 3..5
        self._block = np.array([6 * (P + i) + 3 + j for i in range(count - P) for j in range(3)], dtype=np.int64)
        axis_reader = np.zeros((4, 2))
        axis_reader[:3, 0] = tool_axis
        axis_reader[3, 1] = 1.0
        self._axis_reader = axis_reader

    def prepare(self, target: np.ndarray) -> PreparedTargets:
        """Per-row constants ``(reader, p*, direction basis)`` of validated targets ``(Bt, value_dim)``."""
        rows = target.tolist()
        p_stars = [t[:3] for t in rows] if self._position else [None] * len(rows)
        p_star = np.array(target[:, :3], dtype=np.float64) if self._position else None  # a copy: cached by value
        if self._orientation:  # every reader in one array expression: families prepare hundreds of rows
            readers = np.zeros((len(rows), 4, 4))
            readers[:, :3, :3] = rotations_transposed(target[:, -4:])
            readers[:, 3, 3] = 1.0
            return PreparedTargets([(reader, p, None) for reader, p in zip(readers, p_stars)], readers, p_star)
        if not self._direction:  # position rows alone
            return PreparedTargets([(None, p, None) for p in p_stars], None, p_star)
        return PreparedTargets([(self._axis_reader, p, (t[-3:], *perpendicular_basis(t[-3:])))
                                for t, p in zip(rows, p_stars)], None, p_star)

    @property
    def batchable(self) -> bool:
        """Whether :meth:`batch` serves this kind (no axis rows: position, orientation, pose)."""
        return not self._direction

    def batch(self, H: np.ndarray, Jg: np.ndarray, prepared: PreparedTargets) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`row` on arrays, with the product by the Jacobian: ``r (B, m)`` and ``J_r (B, m, n)`` of end poses
        ``H (B, 4, 4)`` with geometric Jacobians ``Jg (B, 6, n)`` (:attr:`batchable` kinds; ``prepared`` of 1 or B
        targets)."""
        B, count = H.shape[0], self._count
        r, J = np.empty((B, count)), np.empty((B, count, Jg.shape[-1]))
        P = 0
        if self._position:
            assert prepared.p_star is not None
            r[:, :3] = H[:, :3, 3] - prepared.p_star
            J[:, :3] = Jg[:, :3]
            P = 3
        if self._orientation:
            assert prepared.readers is not None
            e, Jinv = orientation_errors(np.matmul(H[:, :3, :3], prepared.readers[:, :3, :3]))
            r[:, P:] = e
            J[:, P:] = np.matmul(Jinv, Jg[:, 3:])
        if self._all_rows:
            return r, J
        return r[:, self.rows], J[:, self.rows]

    def row(self, H: np.ndarray, const: tuple) -> tuple[list[float], np.ndarray]:
        """Residual ``(m,)`` and ``A (m, 6)`` (``J_r = A J``) of the end pose ``H (4, 4)``."""
        reader, p_star, basis = const
        if reader is None:  # position
            p = H[:3, 3].tolist()
            r = [p[0] - p_star[0], p[1] - p_star[1], p[2] - p_star[2]]
        else:
            X = np.dot(H, reader).ravel().tolist()
            if basis is None:  # orientation kinds: X = [R R*^T, p] row-major
                M = (X[0], X[1], X[2], X[4], X[5], X[6], X[8], X[9], X[10])
                r, self._A_flat[self._block] = orientation_error(M)
                p = (X[3], X[7], X[11])
            else:  # axis kinds: X = [R u, p]
                ra, G = axis_error((X[0], X[2], X[4]), *basis)
                self._A_flat[self._block] = G
                p, r = (X[1], X[3], X[5]), ra
            if p_star is not None:
                r = [p[0] - p_star[0], p[1] - p_star[1], p[2] - p_star[2], *r]
        if self._all_rows:
            return r, self._A
        return [r[i] for i in self.rows], self._A[self.rows]


def rotations_transposed(quat: np.ndarray) -> np.ndarray:
    """``R(q)^T (B, 3, 3)`` of unit quaternions ``quat: (B, 4)`` as ``(w, x, y, z)``.

    Every entry is linear in the products ``q_a q_b`` (``1 - 2 (y^2 + z^2)``, ``2 (x y + z w)``, ...), so one outer
    product and one matrix product give them all, with the rounding of the entry-by-entry formula (the factors
    are powers of two and the zero terms add nothing).
    """
    quat = np.asarray(quat, dtype=np.float64)
    products = (quat[:, :, None] * quat[:, None, :]).reshape(-1, 16)
    return (products @ _QUAT_WEIGHTS + _QUAT_CONSTANT).reshape(-1, 3, 3)


def _quaternion_weights() -> tuple[np.ndarray, np.ndarray]:
    """``(16, 9)`` weights of the products ``q_a q_b`` (index ``4 a + b``, ``w, x, y, z = 0..3``) and the ``(9,)``
    constant of the row-major entries of ``R^T``."""
    w, x, y, z = range(4)
    terms = {  # entry (i, j) of R^T: [(factor, a, b), ...]
        (0, 0): [(-2, y, y), (-2, z, z)], (0, 1): [(2, x, y), (2, z, w)], (0, 2): [(2, x, z), (-2, y, w)],
        (1, 0): [(2, x, y), (-2, z, w)], (1, 1): [(-2, x, x), (-2, z, z)], (1, 2): [(2, y, z), (2, x, w)],
        (2, 0): [(2, x, z), (2, y, w)], (2, 1): [(2, y, z), (-2, x, w)], (2, 2): [(-2, x, x), (-2, y, y)],
    }
    weights, constant = np.zeros((16, 9)), np.zeros(9)
    for (i, j), entry in terms.items():
        for factor, a, b in entry:
            weights[4 * a + b, 3 * i + j] = factor
        constant[3 * i + j] = 1.0 if i == j else 0.0
    return weights, constant


_QUAT_WEIGHTS, _QUAT_CONSTANT = _quaternion_weights()
