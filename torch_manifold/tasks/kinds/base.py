"""The base of an end-link task kind (:class:`EndKind`), the registry every kind enters, and the helpers kinds share.

A kind is a small stateless class, one instance per kind, registered by :func:`register_kind` under its
:attr:`EndKind.name` (the string ``ChainTask(kind=...)`` takes). It holds everything the tiers ask of it:

* the value map ``value(p (B, 3), R (B, 3, 3), u (3,)) -> (B, value_dim)`` (what ``forward`` returns and what a
  target holds) and the target normalisation ``normalize((B, value_dim)) -> (B, value_dim)``;
* the residual and its Jacobian form ``error(T (B, 4, 4), J (B, 6, n) | None, target, u, module) ->
  (r (B, m), J_r (B, m, n) | None)``, ``J_r`` written from the geometric Jacobian ``J`` (rows ``[linear;
  angular]``, world frame), with the residual rows named by :attr:`EndKind.components`;
* the interpolation of task paths: a family of targets is first put in one chart (:meth:`EndKind.align_family`,
  e.g. quaternions in one hemisphere), then held values are ``normalize((1 - u) p_k + u p_{k+1})``
  (:mod:`torch_manifold.planning.targets`);
* what the array tiers need: :attr:`EndKind.arrays` (how the numpy rows and the pinocchio backend write it,
  :mod:`~torch_manifold.tasks.end_error_numpy`) and :attr:`EndKind.compiled` (the flags of the numba kernels,
  :mod:`torch_manifold.compiled.task_error`); ``None`` for either means that tier has no form of the kind and
  the torch path serves it.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, NamedTuple

import torch

from ...errors import ManifoldError

Tensor = torch.Tensor

TOOL_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
             "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}


class ArrayForm(NamedTuple):
    """How the numpy rows write a kind (:class:`~torch_manifold.tasks.end_error_numpy.NumpyEndError`): ``position``,
    whether the first three residual rows are ``p - p*``; ``angular``, the rows after them: ``"log"``
    (``log(R R*^T)``, Jacobian ``J_l^{-1}(e) J_omega``), ``"axis"`` (tool-axis alignment) or ``None``."""

    position: bool
    angular: str | None


class CompiledFlags(NamedTuple):
    """The integer flags of the numba kernels (:func:`~torch_manifold.compiled.task_error.error_row`): the position
    rows ``p - p*`` and the orientation rows ``log(R R*^T)``, in that order."""

    position: bool
    orientation: bool


def any_true(mask: Tensor) -> bool:
    """``bool(mask.any())``, or False while tracing under ``torch.func`` transforms."""
    try:
        return bool(mask.any())
    except RuntimeError:
        return False


def tool_axis_vector(tool_axis: str | Sequence[float] | Tensor, dtype: torch.dtype) -> Tensor:
    """The unit tool axis ``u (3,)`` in the end-link frame of ``tool_axis=`` (a name of :data:`TOOL_AXES` or a
    3-vector)."""
    if isinstance(tool_axis, str) and tool_axis not in TOOL_AXES:
        raise ManifoldError(f"tool_axis must be one of {tuple(TOOL_AXES)} or a 3-vector, got {tool_axis!r}")
    u = torch.as_tensor(TOOL_AXES[tool_axis] if isinstance(tool_axis, str) else tool_axis, dtype=dtype)
    if u.shape != (3,) or not bool(torch.isfinite(u).all()) or float(u.norm()) < 1e-12:
        raise ManifoldError(f"tool_axis must be a finite nonzero 3-vector, got {u.tolist()}")
    return u / u.norm()


class EndKind:
    """One end-link task kind (module docstring). Subclasses set the class attributes and write :meth:`value` and
    :meth:`error`; the defaults of the rest fit kinds without an angle chart of their own.

    Attributes:
        name: the kind's string (``ChainTask(kind=name)``, ``task.kind``).
        value_dim: size of a value and of a target; components: the residual row names (``m = len``).
        needs_position, needs_rotation: what :meth:`ChainTask.pose_target` must be given.
        unit_start, unit_name: the value's columns from ``unit_start`` on are scaled to unit norm by
            :meth:`normalize` (a quaternion or a direction; ``None``: nothing is).
        quaternion: the columns of a ``(w, x, y, z)`` quaternion, put in one hemisphere along a family.
        arrays: the numpy rows' form (:class:`ArrayForm`), ``None``: none (no pinocchio backend either).
    """

    name: ClassVar[str]
    value_dim: ClassVar[int]
    components: ClassVar[tuple[str, ...]]
    needs_position: ClassVar[bool] = True
    needs_rotation: ClassVar[bool] = True
    unit_start: ClassVar[int | None] = None
    unit_name: ClassVar[str] = "direction"
    quaternion: ClassVar[slice | None] = None
    arrays: ClassVar[ArrayForm | None] = None

    @property
    def compiled(self) -> CompiledFlags | None:
        """The numba kernels' flags of this kind, ``None`` where they have no form of it (the torch path, or the
        numpy rows of :attr:`arrays`, serve it). The kernels write the position and ``log`` rows."""
        form = self.arrays
        if form is None or form.angular == "axis":
            return None
        return CompiledFlags(form.position, form.angular == "log")

    def rows(self, components: Sequence[str | int] | str | int | None) -> list[int]:
        """The residual rows that ``components`` (names or indices, None for all) keeps."""
        names = self.components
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
                raise ManifoldError(f"unknown component {c!r} for kind {self.name!r}; choose from {names} or "
                                    f"indices 0..{len(names) - 1}")
        if not rows or len(set(rows)) != len(rows):
            raise ManifoldError(f"components must be a non-empty selection without repeats, got {tuple(components)}")
        return rows

    def value(self, p: Tensor, R: Tensor, tool_axis: Tensor) -> Tensor:
        """Task value ``(B, value_dim)`` of end-link poses ``p: (B, 3)``, ``R: (B, 3, 3)`` (tool axis ``u (3,)``)."""
        raise NotImplementedError

    def normalize(self, target: Tensor) -> Tensor:
        """``target (B, value_dim)`` with the columns from :attr:`unit_start` on scaled to unit norm (an error for a
        zero part); unchanged when the kind has none."""
        start = self.unit_start
        if start is None:
            return target
        part = target[:, start:]
        norm = part.norm(dim=-1, keepdim=True)
        if any_true(norm < 1e-9):
            raise ManifoldError(f"target {self.unit_name} must be nonzero")
        return torch.cat((target[:, :start], part / norm), -1)

    def torch_module(self, dtype: torch.dtype) -> torch.nn.Module | None:
        """Per-task torch state of :meth:`error` (a module, so ``.to()`` moves its buffers), or None."""
        return None

    def error(self, T: Tensor, J: Tensor | None, target: Tensor, tool_axis: Tensor,
              module: torch.nn.Module | None) -> tuple[Tensor, Tensor | None]:
        """Residual ``(B, m_full)`` of end poses ``T: (B, 4, 4)`` against normalised targets ``(1 or B, value_dim)``
        and, given the geometric Jacobian ``J: (B, 6, n)``, its Jacobian ``(B, m_full, n)`` (every row of
        :attr:`components`; ``module`` is :meth:`torch_module`'s)."""
        raise NotImplementedError

    def align_family(self, targets: Tensor) -> Tensor:
        """``targets: (T, value_dim)`` (normalised) in one chart, so the straight interpolation between neighbours
        is the short way: each :attr:`quaternion` in the hemisphere of the one before (the same rotations)."""
        cols = self.quaternion
        if cols is None or targets.shape[0] < 2:
            return targets
        out = targets.clone()
        quat = out[:, cols]
        for t in range(1, out.shape[0]):
            if float((quat[t] * quat[t - 1]).sum()) < 0:
                quat[t] = -quat[t]
        out[:, cols] = quat
        return out

    def __reduce__(self):
        """A registered kind pickles and copies as its name (the registry's instance comes back)."""
        if REGISTRY.get(self.name) is self:
            return resolve_kind, (self.name,)
        return super().__reduce__()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, value_dim={self.value_dim}, components={self.components})"


REGISTRY: dict[str, EndKind] = {}
"""Every registered kind by name, in the order they were registered."""


def register_kind(cls: type[EndKind]) -> type[EndKind]:
    """Class decorator: enter one instance of ``cls`` in :data:`REGISTRY` under ``cls.name`` (a second kind of the
    same name is refused)."""
    if not issubclass(cls, EndKind):
        raise ManifoldError(f"register_kind takes EndKind subclasses, got {cls!r}")
    if cls.name in REGISTRY and type(REGISTRY[cls.name]) is not cls:
        raise ManifoldError(f"a kind named {cls.name!r} is already registered ({type(REGISTRY[cls.name]).__name__})")
    if len(cls.components) == 0 or cls.value_dim < 1:
        raise ManifoldError(f"kind {cls.name!r} needs a value and at least one residual row")
    REGISTRY[cls.name] = cls()
    return cls


def resolve_kind(kind: str | EndKind | type[EndKind]) -> EndKind:
    """The kind of ``ChainTask(kind=...)``: a registered name, an :class:`EndKind` or an EndKind subclass."""
    if isinstance(kind, EndKind):
        return kind
    if isinstance(kind, type) and issubclass(kind, EndKind):
        return REGISTRY[kind.name] if type(REGISTRY.get(kind.name)) is kind else kind()
    if isinstance(kind, str) and kind in REGISTRY:
        return REGISTRY[kind]
    raise ManifoldError(f"unknown kind {kind!r}; choose from {tuple(REGISTRY)} (or pass an EndKind)")
