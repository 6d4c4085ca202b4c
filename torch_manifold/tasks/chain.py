"""Task maps of a serial chain's end link: position, orientation, pose and tool-axis alignment.

Kinds (``value`` is what ``forward`` returns and what a target holds; ``m`` the residual size) are the classes
of :mod:`torch_manifold.tasks.kinds`, one module per kind (its docstring has the table of the built-in ones);
``kind=`` takes a registered name or an :class:`~torch_manifold.tasks.kinds.EndKind`, and ``task.kind`` is the
name, ``task.end_kind`` the kind.

"World" is the base link's frame. The Jacobian of ``log(R R*^T)`` is ``J_l^{-1}(e) J_omega`` with
``J_omega`` the world-frame angular Jacobian and ``J_l^{-1}`` the inverse left Jacobian of SO(3).

Axis alignment ("the tool z axis points along ``d``"): ``u`` is the tool axis in the end-link
frame (``tool_axis=``, default ``"z"``), ``a = R(q) u`` its world direction and ``d`` the target
direction. The error is the rotation vector of the shortest rotation from ``d`` to ``a`` in a
fixed basis of the plane perpendicular to ``d`` (:mod:`torch_manifold.tasks.axis`): its norm is
the angle between ``a`` and ``d``, it is zero only for ``a = d`` and smooth there; rotations about
``d`` leave it unchanged (the 1-DoF freedom a 5-D task leaves). Like ``log`` at ``pi`` it has no
well-defined gradient at ``a = -d``.

``components=`` keeps a subset of residual rows by name (``x y z`` position, ``rx ry rz``
orientation, ``a1 a2`` axis: the kind's ``components``) or by index; the value and the target keep their full
size.

Targets may also be homogeneous ``(4, 4)`` or ``(B, 4, 4)`` matrices of the end-link pose (for
a kind of four values, such as ``orientation``, a 2-D ``(4, 4)`` input means four values, so pass matrices as
``(B, 4, 4)`` there); :meth:`ChainTask.pose_target` builds a target from a position and a
rotation matrix or quaternion. Rotation matrices are checked (:mod:`torch_manifold.tasks.targets`).

Backends of :meth:`ChainTask.linearize` (``backend=``): ``"torch"``, the batched
:class:`~torch_manifold.kinematics.CompiledChain` path (the reference; the only one for autograd,
``torch.func``, CUDA and float32); ``"pinocchio"`` (the ``[fast]`` extra), CPU float64 calls without
grad row by row with pinocchio and the error in Python floats (:mod:`torch_manifold.tasks.small_batch`,
the same values to round-off; from :data:`~torch_manifold.tasks.small_batch.BATCHED_ERROR_ROWS` rows on,
kinematics and error on arrays instead); ``"auto"`` (default), pinocchio for those calls up to
:data:`~torch_manifold.tasks.small_batch.PINOCCHIO_MAX_BATCH` rows when it can, else torch; with numba (also
``[fast]``) the compiled array kernel of the position, orientation and pose kinds takes those calls at every
batch size instead. The samplers'
numpy loops take :meth:`ChainTask.numpy_kernel`: the pinocchio backend's kernel, or without pinocchio the
array kernel (:mod:`torch_manifold.tasks.array_kernel`) for the position, orientation and pose kinds; with numba
installed (also ``[fast]``) those kinds' arrays go through its compiled twin at every batch size
(:mod:`torch_manifold.tasks.fused_kernel`).
"""
from __future__ import annotations

import os
import warnings
from collections.abc import Sequence

import torch

from ..errors import ManifoldError
from ..kinematics import CompiledChain
from . import targets
from .array_kernel import ArrayLinearize
from .base import SEED_RANGE_PRISMATIC, TaskMap
from .end_error_numpy import NumpyEndError
from .kinds import KINDS, EndKind, resolve_kind, tool_axis_vector  # noqa: F401  (KINDS: importable here)
from .small_batch import NumpyLinearize, PinocchioLinearize, dtype_and_device_ok, pinocchio_kernel

Tensor = torch.Tensor

BACKENDS = ("auto", "torch", "pinocchio")
LEGACY_END_LINK = "panda_link8"  # from_urdf's old default; kept for one release on ambiguous URDFs


def default_end_link(path_or_string: str | os.PathLike, base_link: str | None = None) -> str:
    """The URDF's unique tip below ``base_link`` (see :func:`~torch_manifold.kinematics.urdf_source.tip_links`).

    Raises naming the candidate tips when there are several; for one release, a URDF with
    ``panda_link8`` then gives ``panda_link8`` with a ``DeprecationWarning`` (the old default).
    """
    from ..kinematics.urdf_source import link_names, tip_links

    tips = tip_links(path_or_string, base_link)
    if len(tips) == 1:
        return tips[0]
    if LEGACY_END_LINK in link_names(path_or_string):
        warnings.warn(
            f"ChainTask.from_urdf without end_link= used {LEGACY_END_LINK!r} on a URDF with several tips {tips}; "
            "this fallback will be removed: pass end_link= explicitly", DeprecationWarning, stacklevel=3)
        return LEGACY_END_LINK
    raise ManifoldError(f"the URDF has {len(tips)} candidate end links {tips}; pass end_link= to choose one")


class ChainTask(TaskMap):
    """End-link task of a serial chain (see the module docstring for kinds, residuals and backends).

    Args:
        chain: a :class:`~torch_manifold.kinematics.CompiledChain`, or a pytorch-kinematics
            ``SerialChain``/``Chain`` (compiled here; its origins are float32-exact only, see
            :mod:`torch_manifold.kinematics.pk_source`). Use :meth:`from_urdf` for a URDF.
        kind: ``"position"``, ``"orientation"``, ``"pose"``, ``"axis"``, ``"position+axis"``, another name of
            :data:`~torch_manifold.tasks.kinds.KINDS`, or an :class:`~torch_manifold.tasks.kinds.EndKind`.
        components: optional subset of residual rows (names or indices).
        tool_axis: tool axis ``u`` in the end-link frame for the axis kinds: ``"x"``, ``"y"``,
            ``"z"`` (default), ``"-x"``, ... or a 3-vector.
        end_link, base_link: pick the chain out of a pytorch-kinematics ``Chain``.
        dtype: dtype of all buffers (float64 by default).
        backend: ``"auto"`` (default), ``"torch"`` or ``"pinocchio"`` for :meth:`linearize`.
            ``"pinocchio"`` needs pinocchio and a chain read from a URDF (raises otherwise) and
            takes every eligible call whatever its batch size.

    Joint limits come from the chain (:func:`~torch_manifold.kinematics.joint_limits`): continuous
    joints and revolute joints with a range of at least ``2 pi`` are periodic on ``[-pi, pi]``;
    other revolute joints keep their limits and are not periodic; prismatic joints are never
    periodic.

    ``forward(q): (B, n) -> (B, value_dim)``; ``residual``: ``(B, m)``; ``jacobian``: ``(B, m, n)``.
    """

    chain: CompiledChain
    tool_axis: Tensor
    _rows: Tensor
    _end_error: torch.nn.Module | None
    end_kind: EndKind

    def __init__(
        self,
        chain,
        kind: str | EndKind = "pose",
        components: Sequence[str | int] | None = None,
        tool_axis: str | Sequence[float] | Tensor = "z",
        end_link: str | None = None,
        base_link: str | None = None,
        dtype: torch.dtype = torch.float64,
        backend: str = "auto",
    ) -> None:
        end_kind = resolve_kind(kind)
        if backend not in BACKENDS:
            raise ManifoldError(f"unknown backend {backend!r}; choose from {BACKENDS}")
        if isinstance(chain, CompiledChain):
            if end_link not in (None, chain.end_link) or base_link not in (None, chain.base_link):
                raise ManifoldError("end_link/base_link cannot re-select a compiled chain; compile the chain you need")
            compiled = chain.to(dtype)
        else:
            compiled = CompiledChain.from_pk(chain, end_link, base_link, dtype=dtype)
        rows = end_kind.rows(components)
        super().__init__(compiled.n, len(rows), value_dim=end_kind.value_dim, lower=compiled.lower.clone(),
                         upper=compiled.upper.clone(), periodic=compiled.periodic.clone(), dtype=dtype)
        self.chain = compiled
        self.end_kind = end_kind
        self.kind = end_kind.name
        self.components = tuple(end_kind.components[i] for i in rows)
        self._all_rows = len(rows) == len(end_kind.components)
        self.register_buffer("_rows", torch.tensor(rows, dtype=torch.long))
        self.register_buffer("tool_axis", tool_axis_vector(tool_axis, dtype))
        self._end_error = end_kind.torch_module(dtype)  # the kind's torch state (a submodule: moved by .to())
        self.backend = backend
        # the task error on arrays, where the kind has an array form
        error = None if end_kind.arrays is None else NumpyEndError(end_kind, rows, self.tool_axis.tolist())
        self._arrays = None if error is None or not error.batchable else ArrayLinearize(
            self.chain.spec, error, self.chain.fk_and_jacobian)
        self._small_batch = self._make_small_batch(backend, error)

    def _make_small_batch(self, backend: str, error: NumpyEndError | None) -> PinocchioLinearize | None:
        """The pinocchio kernel for ``backend`` (None when the torch path is the only one)."""
        if backend == "torch":
            return None
        if error is None:
            if backend == "pinocchio":
                raise ManifoldError(f"kind {self.kind!r} has no array form: backend='pinocchio' cannot serve it "
                                    "(use 'auto' or 'torch')")
            return None
        return pinocchio_kernel(self.chain, error, backend, usable=dtype_and_device_ok(self), arrays=self._arrays)

    @classmethod
    def from_urdf(
        cls,
        path_or_string: str | os.PathLike,
        end_link: str | None = None,
        kind: str | EndKind = "pose",
        base_link: str | None = None,
        **kwargs,
    ) -> ChainTask:
        """Task of ``base_link -> end_link`` in a URDF path or XML string (exact float64 origins).

        ``end_link`` defaults to the URDF's unique tip (:func:`default_end_link`; an error lists the
        candidates when there are several); ``base_link`` to the URDF's root; ``kwargs`` go to the
        constructor (``components``, ``tool_axis``, ``dtype``, ``backend``).
        """
        if end_link is None:
            end_link = default_end_link(path_or_string, base_link)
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

    def _unbounded_seed_range(self) -> Tensor:
        """Prismatic variables draw unlimited seeds within ``SEED_RANGE_PRISMATIC`` metres."""
        spec, base = self.chain.spec, super()._unbounded_seed_range()
        prismatic = {int(v) for v, kind in zip(spec.variable, spec.joint_types) if kind == "prismatic"}
        mask = torch.tensor([j in prismatic for j in range(self.n)], device=base.device)
        return torch.where(mask, torch.full_like(base, SEED_RANGE_PRISMATIC), base)

    # ------------------------------------------------------------------ targets
    def _value_from_pose(self, p: Tensor, R: Tensor) -> Tensor:
        """Task value of end-link poses ``p: (B, 3)``, ``R: (B, 3, 3)`` -> ``(B, value_dim)``."""
        return self.end_kind.value(p, R, self.tool_axis)

    def _is_matrix_target(self, t: Tensor) -> bool:
        if t.dim() == 3 and t.shape[-2:] == (4, 4):
            return True
        return t.dim() == 2 and t.shape == (4, 4) and self.value_dim != 4

    def _validate_target(self, target: Tensor | float) -> Tensor:
        """Value-shaped targets, or ``(4, 4)``/``(B, 4, 4)`` homogeneous matrices -> ``(1 or B, value_dim)``."""
        dtype = self._check_usable_dtype()
        t = torch.as_tensor(target, dtype=dtype, device=self.device)
        if self._is_matrix_target(t):
            p, R = targets.split_homogeneous(t.reshape(-1, 4, 4), "target", targets.input_dtype(target, dtype))
            t = self._value_from_pose(p, R)
        return super()._validate_target(t)

    def _normalize_target(self, target: Tensor) -> Tensor:
        return self.end_kind.normalize(target)

    def pose_target(self, position: Tensor | None = None, rotation: Tensor | None = None) -> Tensor:
        """Target of this task's kind from an end-link pose.

        Args:
            position: ``(3,)`` or ``(B, 3)``; needed by the kinds with a position (``needs_position``).
            rotation: ``(3, 3)``/``(B, 3, 3)`` rotation matrices (checked: orthonormal with det +1,
                to :data:`~torch_manifold.tasks.targets.ROTATION_TOLERANCE`) or ``(4,)``/``(B, 4)``
                nonzero quaternions ``(w, x, y, z)``; needed by every kind but ``position``
                (``needs_rotation``).

        Returns ``(value_dim,)`` for unbatched input, else ``(B, value_dim)``.
        """
        self._check_usable_dtype()
        if self.end_kind.needs_position and position is None:
            raise ManifoldError(f"kind {self.kind!r} needs a position")
        if self.end_kind.needs_rotation and rotation is None:
            raise ManifoldError(f"kind {self.kind!r} needs a rotation (3x3 matrix or wxyz quaternion)")
        dtype, device = self.dtype, self.device
        p, single_p = targets.as_positions(position, dtype, device) if position is not None else (None, True)
        R, single_r = targets.as_rotations(rotation, dtype, device) if rotation is not None else (None, True)
        if R is None:
            assert p is not None
            R = torch.eye(3, dtype=dtype, device=device).expand(p.shape[0], 3, 3)
        if p is None:
            p = torch.zeros(R.shape[0], 3, dtype=dtype, device=device)
        if p.shape[0] != R.shape[0] and 1 not in (p.shape[0], R.shape[0]):
            raise ManifoldError(f"position batch {p.shape[0]} and rotation batch {R.shape[0]} do not match")
        B = max(p.shape[0], R.shape[0])
        value = self._normalize_target(self._value_from_pose(p.expand(B, 3), R.expand(B, 3, 3)))
        return value[0] if single_p and single_r else value

    # ------------------------------------------------------------------ task map hooks
    def _value(self, q: Tensor) -> Tensor:
        T = self.chain.forward_kinematics(q)
        return self._value_from_pose(T[:, :3, 3], T[:, :3, :3])

    def _error(self, T: Tensor, J: Tensor | None, target: Tensor) -> tuple[Tensor, Tensor | None]:
        """Residual ``(B, m)`` of end poses ``T: (B, 4, 4)`` and, given ``J: (B, 6, n)``, its Jacobian ``(B, m, n)``
        (the kind's :meth:`~torch_manifold.tasks.kinds.EndKind.error`, then the rows of ``components``)."""
        r, Jr = self.end_kind.error(T, J, target, self.tool_axis, self._end_error)
        if not self._all_rows:
            r = r.index_select(-1, self._rows)
            Jr = None if Jr is None else Jr.index_select(-2, self._rows)
        return r, Jr

    def _residual(self, q: Tensor, target: Tensor) -> Tensor:
        return self._error(self.chain.forward_kinematics(q), None, target)[0]

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Residual ``(B, m)`` and Jacobian ``(B, m, n)``, unchecked (:meth:`TaskMap.linearize`; backends above)."""
        small_batch = self._small_batch
        if small_batch is not None and small_batch.accepts(q, target):
            return small_batch(q, target)
        return self._torch_linearize(q, target)

    def residual_and_jacobian(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`TaskMap.residual_and_jacobian`; plain CPU float64 configurations the pinocchio backend takes go to it
        as arrays (the same checks, without the tensor bookkeeping around a small batch)."""
        small_batch = self._small_batch
        q_np = None if small_batch is None else small_batch.rows_of(q)
        if small_batch is None or q_np is None:
            return super().residual_and_jacobian(q, target)
        checked = self.check_target(target, q_np.shape[0])
        arrays = small_batch.linearize_checked(q_np, checked)
        if arrays is None:  # the target requires grad
            r, J = self._torch_linearize(torch.from_numpy(q_np), checked)
            return (r[0], J[0]) if q.dim() == 1 else (r, J)
        r_np, J_np = arrays
        if q.dim() == 1:
            r_np, J_np = r_np[0], J_np[0]
        return torch.from_numpy(r_np), torch.from_numpy(J_np)

    def _torch_linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        T, J = self.chain.fk_and_jacobian(q)
        r, Jr = self._error(T, J, target)
        assert Jr is not None
        return r, Jr

    def numpy_kernel(self):
        """``linearize`` on float64 numpy arrays (the samplers' small-batch loops, :mod:`torch_manifold.arrays`).

        ``(q (B, n), target (1 or B, value_dim)) -> (r (B, m), J (B, m, n))``: the pinocchio backend's rows where it
        serves this task (:mod:`~torch_manifold.tasks.small_batch`), else, for the position, orientation and pose
        kinds, kinematics and error on arrays (:class:`~torch_manifold.tasks.array_kernel.ArrayLinearize`). None
        with ``backend="torch"``, for float32 or CUDA tasks, for the axis kinds without pinocchio, and where the
        kinematics of either disagree with the torch chain.
        """
        small_batch = self._small_batch
        if small_batch is not None and small_batch.ready():
            return NumpyLinearize(small_batch, self._torch_linearize)
        arrays = self._arrays
        if self.backend != "auto" or arrays is None or not dtype_and_device_ok(self) or not arrays.ready():
            return None
        return arrays

    def backend_for(self, q: Tensor, target: Tensor) -> str:
        """``"numba"`` (the compiled array kernel), ``"pinocchio"`` or ``"torch"``: the backend :meth:`linearize`
        would use for this call."""
        small_batch = self._small_batch
        if small_batch is None or not small_batch.accepts(q, target):
            return "torch"
        return "numba" if small_batch.compiled else "pinocchio"

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        small_batch = getattr(self, "_small_batch", None)
        if small_batch is not None:  # the torch reference changed: rebuild and re-check on first use
            small_batch.reset()
            if not dtype_and_device_ok(self):
                small_batch.failure = f"the task is {self.dtype} on {self.device}"
        arrays = getattr(self, "_arrays", None)
        if arrays is not None:
            arrays.reset()
        return out

    def end_pose(self, q: Tensor) -> Tensor:
        """End-link pose ``(B, 4, 4)`` in the base-link frame."""
        q, single = self._batch(q)
        T = self.chain.forward_kinematics(q)
        return T[0] if single else T

    def extra_repr(self) -> str:
        return (f"kind={self.kind!r}, {self.chain.base_link!r} -> {self.chain.end_link!r}, n={self.n}, m={self.m}, "
                f"components={self.components}, backend={self.backend!r}")
