"""Task maps of a serial chain's end link: position, orientation, pose and tool-axis alignment.

Kinds (``value`` is what ``forward`` returns and what a target holds; ``m`` the residual size):

==================  =====================================  ====  ===================================
kind                value                                  m     residual
==================  =====================================  ====  ===================================
``position``        ``p (3)``                              3     ``p(q) - p*``
``orientation``     quaternion ``(w, x, y, z)`` (4)        3     ``log(R(q) R*^T)`` (world frame)
``pose``            ``p`` and quaternion (7)               6     both of the above
``axis``            world tool axis ``a = R(q) u`` (3)     2     axis-alignment error (below)
``position+axis``   ``p`` and ``a`` (6)                    5     position error and axis error
==================  =====================================  ====  ===================================

Axis alignment ("the tool z axis points along ``d``"): ``u`` is the tool axis in the end-link
frame (``tool_axis=``, default ``"z"``), ``a = R(q) u`` its world direction and ``d`` the target
direction. The error is the rotation vector of the shortest rotation from ``d`` to ``a``,
``w = angle(d, a) * (d x a) / |d x a|``, which is perpendicular to ``d``; the residual is its two
coordinates in a fixed orthonormal basis ``(b1, b2)`` of the plane perpendicular to ``d``
(``b1 = normalize(h x d)`` with ``h`` the world x axis, or y when ``d`` is close to x;
``b2 = d x b1``). Its norm is the angle between ``a`` and ``d`` in radians, it is zero only
for ``a = d`` and smooth there; rotations about ``d`` leave it unchanged (the 1-DoF freedom a
5-D task leaves). Like ``log`` at ``pi`` it has no well-defined gradient at ``a = -d``.

``components=`` keeps a subset of residual rows by name (``x y z`` position, ``rx ry rz``
orientation, ``a1 a2`` axis) or by index; the value and the target keep their full size.

Targets may also be homogeneous ``(4, 4)`` or ``(B, 4, 4)`` matrices of the end-link pose (for
kind ``orientation`` a 2-D ``(4, 4)`` input means four quaternions, so pass matrices as
``(B, 4, 4)`` there); :meth:`ChainTask.pose_target` builds a target from a position and a
rotation matrix or quaternion.
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import torch

from .. import so3
from ..errors import ManifoldError
from ..kinematics import CompiledChain
from ..kinematics.orientation import EndPoseError
from ..validation import check_finite
from .base import TaskMap

Tensor = torch.Tensor

# kind -> (value size, residual row names)
KINDS: dict[str, tuple[int, tuple[str, ...]]] = {
    "position": (3, ("x", "y", "z")),
    "orientation": (4, ("rx", "ry", "rz")),
    "pose": (7, ("x", "y", "z", "rx", "ry", "rz")),
    "axis": (3, ("a1", "a2")),
    "position+axis": (6, ("x", "y", "z", "a1", "a2")),
}
_TOOL_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
              "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}
_SMALL = 1e-4


def _any(mask: Tensor) -> bool:
    """``bool(mask.any())``, or False while tracing under ``torch.func`` transforms."""
    try:
        return bool(mask.any())
    except RuntimeError:
        return False


def _resolve_rows(kind: str, components: Sequence[str | int] | None) -> list[int]:
    names = KINDS[kind][1]
    if components is None:
        return list(range(len(names)))
    if isinstance(components, (str, int)):
        components = (components,)
    rows = []
    for c in components:
        if isinstance(c, str) and c in names:
            rows.append(names.index(c))
        elif isinstance(c, int) and not isinstance(c, bool) and 0 <= c < len(names):
            rows.append(c)
        else:
            raise ManifoldError(f"unknown component {c!r} for kind {kind!r}; choose from {names} or indices 0..{len(names) - 1}")
    if not rows or len(set(rows)) != len(rows):
        raise ManifoldError(f"components must be a non-empty selection without repeats, got {tuple(components)}")
    return rows


def _perpendicular_basis(d: Tensor) -> Tensor:
    """Orthonormal rows ``(b1, b2)`` spanning the plane perpendicular to unit ``d: (B, 3)`` -> ``(B, 2, 3)``."""
    use_y = d[:, :1].abs() > 0.9
    helper = torch.cat((~use_y, use_y, torch.zeros_like(use_y)), -1).to(d.dtype)
    b1 = torch.linalg.cross(helper, d)
    b1 = b1 / b1.norm(dim=-1, keepdim=True)
    return torch.stack((b1, torch.linalg.cross(d, b1)), -2)


def axis_alignment_error(a: Tensor, d: Tensor, da: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
    """Axis-alignment residual ``(B, 2)`` of unit axes ``a`` against unit directions ``d`` (both ``(B, 3)``).

    ``da: (B, 3, n)`` is ``d a / d q``; returns the residual and, when ``da`` is given, its
    Jacobian ``(B, 2, n)``. See the module docstring for the definition.
    """
    basis = _perpendicular_basis(d)
    cross = torch.linalg.cross(d, a)
    s = cross.norm(dim=-1, keepdim=True)
    c = (d * a).sum(-1, keepdim=True)
    phi = torch.atan2(s, c)
    small = phi < _SMALL
    s_safe = torch.where(small, torch.ones_like(s), s).clamp_min(1e-300)
    g = torch.where(small, 1 + phi * phi / 6, phi / s_safe)  # phi / sin(phi)
    w = g * cross
    # a = -d exactly: every perpendicular axis is a shortest rotation; report angle pi along b1
    antipodal = (s < 1e-12) & (c < 0)
    w = torch.where(antipodal, math.pi * basis[:, 0], w)
    r = (basis @ w.unsqueeze(-1)).squeeze(-1)
    if da is None:
        return r, None
    # dg/dc with c = cos(phi): -(sin phi - phi cos phi) / sin^3 phi  (-> -1/3 - 2 phi^2 / 15 at 0)
    dg = torch.where(small, -(1.0 / 3 + 2 * phi * phi / 15), -(s - phi * c) / s_safe**3)
    dcross = torch.linalg.cross(d.unsqueeze(-1).expand_as(da), da, dim=-2)  # (B, 3, n)
    dc = (d.unsqueeze(-1) * da).sum(-2, keepdim=True)  # (B, 1, n)
    dw = g.unsqueeze(-1) * dcross + cross.unsqueeze(-1) * (dg.unsqueeze(-1) * dc)
    return r, basis @ dw


class ChainTask(TaskMap):
    """End-link task of a serial chain (see the module docstring for kinds and residuals).

    Args:
        chain: a :class:`~torch_manifold.kinematics.CompiledChain`, or a pytorch-kinematics
            ``SerialChain``/``Chain`` (compiled here; its origins are float32-exact only, see
            :mod:`torch_manifold.kinematics.pk_source`). Use :meth:`from_urdf` for a URDF.
        kind: ``"position"``, ``"orientation"``, ``"pose"``, ``"axis"`` or ``"position+axis"``.
        components: optional subset of residual rows (names or indices).
        tool_axis: tool axis ``u`` in the end-link frame for the axis kinds: ``"x"``, ``"y"``,
            ``"z"`` (default), ``"-x"``, ... or a 3-vector.
        end_link, base_link: pick the chain out of a pytorch-kinematics ``Chain``.
        dtype: dtype of all buffers (float64 by default).

    Joint limits come from the chain (:func:`~torch_manifold.kinematics.joint_limits`): continuous
    joints and revolute joints with a range of at least ``2 pi`` are periodic on ``[-pi, pi]``;
    other revolute joints keep their limits and are not periodic; prismatic joints are never
    periodic.

    ``forward(q): (B, n) -> (B, value_dim)``; ``residual``: ``(B, m)``; ``jacobian``: ``(B, m, n)``.
    """

    def __init__(
        self,
        chain,
        kind: str = "pose",
        components: Sequence[str | int] | None = None,
        tool_axis: str | Sequence[float] | Tensor = "z",
        end_link: str | None = None,
        base_link: str | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        if kind not in KINDS:
            raise ManifoldError(f"unknown kind {kind!r}; choose from {tuple(KINDS)}")
        if isinstance(chain, CompiledChain):
            if end_link is not None and end_link != chain.end_link or base_link is not None and base_link != chain.base_link:
                raise ManifoldError("end_link/base_link cannot re-select a compiled chain; compile the chain you need")
            compiled = chain.to(dtype)
        else:
            compiled = CompiledChain.from_pk(chain, end_link, base_link, dtype=dtype)
        rows = _resolve_rows(kind, components)
        super().__init__(compiled.n, len(rows), value_dim=KINDS[kind][0], lower=compiled.lower.clone(),
                         upper=compiled.upper.clone(), periodic=compiled.periodic.clone(), dtype=dtype)
        self.chain = compiled
        self.kind = kind
        self.components = tuple(KINDS[kind][1][i] for i in rows)
        self._all_rows = len(rows) == len(KINDS[kind][1])
        self.register_buffer("_rows", torch.tensor(rows, dtype=torch.long))
        if isinstance(tool_axis, str) and tool_axis not in _TOOL_AXES:
            raise ManifoldError(f"tool_axis must be one of {tuple(_TOOL_AXES)} or a 3-vector, got {tool_axis!r}")
        u = torch.as_tensor(_TOOL_AXES[tool_axis] if isinstance(tool_axis, str) else tool_axis, dtype=dtype)
        if u.shape != (3,) or not bool(torch.isfinite(u).all()) or float(u.norm()) < 1e-12:
            raise ManifoldError(f"tool_axis must be a finite nonzero 3-vector, got {u.tolist()}")
        self.register_buffer("tool_axis", u / u.norm())
        self._end_error = EndPoseError(kind == "pose", dtype) if kind in ("pose", "orientation") else None

    @classmethod
    def from_urdf(
        cls,
        path_or_string: str | os.PathLike,
        end_link: str = "panda_link8",
        kind: str = "pose",
        base_link: str | None = None,
        **kwargs,
    ) -> "ChainTask":
        """Task of ``base_link -> end_link`` in a URDF path or XML string (exact float64 origins).

        ``base_link`` defaults to the URDF's root; ``kwargs`` go to the constructor
        (``components``, ``tool_axis``, ``dtype``).
        """
        dtype = kwargs.get("dtype", torch.float64)
        return cls(CompiledChain.from_urdf(path_or_string, end_link, base_link, dtype=dtype), kind=kind, **kwargs)

    # ------------------------------------------------------------------ names
    @property
    def joint_names(self) -> list[str]:
        """Names of the variables (columns of ``q``)."""
        return self.chain.variable_names

    @property
    def urdf_path(self):
        """The URDF file the chain was compiled from (``None`` for strings and pk chains)."""
        return getattr(self.chain, "urdf_path", None)

    @property
    def end_link(self) -> str:
        return self.chain.end_link

    @property
    def base_link(self) -> str:
        return self.chain.base_link

    # ------------------------------------------------------------------ targets
    def _value_from_pose(self, p: Tensor, R: Tensor) -> Tensor:
        """Task value of end-link poses ``p: (B, 3)``, ``R: (B, 3, 3)`` -> ``(B, value_dim)``."""
        kind = self.kind
        if kind == "position":
            return p
        if kind in ("axis", "position+axis"):
            a = R @ self.tool_axis.to(R.dtype)
            return a if kind == "axis" else torch.cat((p, a), -1)
        quat = so3.to_quaternion(R)
        return quat if kind == "orientation" else torch.cat((p, quat), -1)

    def _is_matrix_target(self, t: Tensor) -> bool:
        if t.dim() == 3 and t.shape[-2:] == (4, 4):
            return True
        return t.dim() == 2 and t.shape == (4, 4) and self.value_dim != 4

    def check_target(self, target: Tensor | float, batch: int | None = None) -> Tensor:
        """Validate a target (value-shaped, or ``(4, 4)``/``(B, 4, 4)`` homogeneous matrices) -> ``(1 or B, value_dim)``."""
        t = torch.as_tensor(target, dtype=self.dtype, device=self.device)
        if self._is_matrix_target(t):
            H = t.reshape(-1, 4, 4)
            check_finite(H, "target")
            bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=H.dtype, device=H.device)
            R = H[:, :3, :3]
            eye = torch.eye(3, dtype=H.dtype, device=H.device)
            tol = 1e-5 if H.dtype == torch.float32 else 1e-8
            if not bool(torch.allclose(H[:, 3], bottom.expand(H.shape[0], 4))):
                raise ManifoldError("target matrix must be homogeneous: its last row must be [0, 0, 0, 1]")
            if float((R.transpose(-1, -2) @ R - eye).abs().max()) > tol or bool((torch.linalg.det(R) <= 0).any()):
                raise ManifoldError("the rotation block of the target matrix is not a rotation (R^T R != I or det R <= 0)")
            t = self._value_from_pose(H[:, :3, 3], R)
        return super().check_target(t, batch)

    def _normalize_target(self, target: Tensor) -> Tensor:
        kind = self.kind
        if kind == "position":
            return target
        start = 0 if kind in ("orientation", "axis") else 3
        part = target[:, start:]
        norm = part.norm(dim=-1, keepdim=True)
        what = "quaternion" if kind in ("orientation", "pose") else "direction"
        if _any(norm < 1e-9):
            raise ManifoldError(f"target {what} must be nonzero")
        return torch.cat((target[:, :start], part / norm), -1)

    def pose_target(self, position: Tensor | None = None, rotation: Tensor | None = None) -> Tensor:
        """Target of this task's kind from an end-link pose.

        Args:
            position: ``(3,)`` or ``(B, 3)``; needed by the kinds with a position.
            rotation: ``(3, 3)``/``(B, 3, 3)`` rotation matrices or ``(4,)``/``(B, 4)``
                quaternions ``(w, x, y, z)``; needed by every kind but ``position``.

        Returns ``(value_dim,)`` for unbatched input, else ``(B, value_dim)``.
        """
        needs_p = self.kind in ("position", "pose", "position+axis")
        needs_R = self.kind != "position"
        if needs_p and position is None:
            raise ManifoldError(f"kind {self.kind!r} needs a position")
        if needs_R and rotation is None:
            raise ManifoldError(f"kind {self.kind!r} needs a rotation (3x3 matrix or wxyz quaternion)")
        single = True
        p = R = None
        if position is not None:
            p = torch.as_tensor(position, dtype=self.dtype, device=self.device)
            if p.shape[-1:] != (3,) or p.dim() > 2:
                raise ManifoldError(f"position must have shape (3,) or (B, 3), got {tuple(p.shape)}")
            single = p.dim() == 1
            p = p.reshape(-1, 3)
        if rotation is not None:
            rot = torch.as_tensor(rotation, dtype=self.dtype, device=self.device)
            if rot.shape[-2:] == (3, 3) and rot.dim() <= 3:
                single_r = rot.dim() == 2
                R = rot.reshape(-1, 3, 3)
            elif rot.shape[-1:] == (4,) and rot.dim() <= 2:
                single_r = rot.dim() == 1
                norm = rot.norm(dim=-1)
                if bool((norm < 1e-9).any()):
                    raise ManifoldError("rotation quaternion must be nonzero")
                R = so3.from_quaternion(rot.reshape(-1, 4))
            else:
                raise ManifoldError(f"rotation must be (3, 3)/(B, 3, 3) matrices or (4,)/(B, 4) quaternions, got {tuple(rot.shape)}")
            single = single_r if p is None else (single and single_r)
        if p is None:
            p = torch.zeros(R.shape[0], 3, dtype=self.dtype, device=self.device)
        if R is None:
            R = torch.eye(3, dtype=self.dtype, device=self.device).expand(p.shape[0], 3, 3)
        if p.shape[0] != R.shape[0] and 1 not in (p.shape[0], R.shape[0]):
            raise ManifoldError(f"position batch {p.shape[0]} and rotation batch {R.shape[0]} do not match")
        B = max(p.shape[0], R.shape[0])
        check_finite(p, "position")
        check_finite(R, "rotation")
        value = self._value_from_pose(p.expand(B, 3), R.expand(B, 3, 3))
        value = self._normalize_target(value) if self.kind != "position" else value
        return value[0] if single else value

    # ------------------------------------------------------------------ task map hooks
    def _value(self, q: Tensor) -> Tensor:
        T = self.chain.forward_kinematics(q)
        return self._value_from_pose(T[:, :3, 3], T[:, :3, :3])

    def _error(self, T: Tensor, J: Tensor | None, target: Tensor) -> tuple[Tensor, Tensor | None]:
        """Residual ``(B, 6 or fewer)`` (all rows of the kind) and optionally its Jacobian."""
        kind = self.kind
        end_error = self._modules.get("_end_error")  # (dict lookup: cheaper than Module.__getattr__)
        if end_error is not None:  # pose / orientation: one fused pass (kinematics.orientation)
            r, Jout = end_error.forward(T, target, J)  # (no hooks: skip Module.__call__ on the hot path)
            if not self._all_rows:
                r = r.index_select(-1, self._rows)
                Jout = None if Jout is None else Jout.index_select(-2, self._rows)
            return r, Jout
        parts, jacs = [], []
        if kind in ("position", "position+axis"):
            parts.append(T[:, :3, 3] - target[:, :3])
            if J is not None:
                jacs.append(J[:, :3])
        if kind in ("axis", "position+axis"):
            a = T[:, :3, :3] @ self.tool_axis
            da = None
            if J is not None:  # d a / d q_j = omega_j x a
                da = torch.linalg.cross(J[:, 3:], a.unsqueeze(-1).expand_as(J[:, 3:]), dim=-2)
            r, Jr = axis_alignment_error(a, target[:, -3:].expand_as(a), da)
            parts.append(r)
            jacs.append(Jr)
        r = parts[0] if len(parts) == 1 else torch.cat(parts, -1)
        Jout = None
        if J is not None:
            Jout = jacs[0] if len(jacs) == 1 else torch.cat(jacs, -2)
        if not self._all_rows:
            r = r.index_select(-1, self._rows)
            Jout = None if Jout is None else Jout.index_select(-2, self._rows)
        return r, Jout

    def _residual(self, q: Tensor, target: Tensor) -> Tensor:
        return self._error(self.chain.forward_kinematics(q), None, target)[0]

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        T, J = self._modules["chain"].fk_and_jacobian(q)  # (dict lookup: cheaper than Module.__getattr__)
        return self._error(T, J, target)

    def end_pose(self, q: Tensor) -> Tensor:
        """End-link pose ``(B, 4, 4)`` in the base-link frame."""
        q, single = self._batch(q)
        T = self.chain.forward_kinematics(q)
        return T[0] if single else T

    def extra_repr(self) -> str:
        return (f"kind={self.kind!r}, {self.chain.base_link!r} -> {self.chain.end_link!r}, n={self.n}, m={self.m}, "
                f"components={self.components}")
