"""A plain, source-independent description of one serial chain (numpy float64, no torch).

Both sources (a URDF parsed by yourdfpy, a pytorch-kinematics chain) produce a
:class:`ChainSpec`; :class:`~torch_manifold.kinematics.CompiledChain` turns it into tensors.

Model of the chain (``k`` moving joints, ``n`` independent variables):

``T_end(q) = O_1 M_1(theta_1) O_2 M_2(theta_2) ... O_k M_k(theta_k) T_tail``

* ``O_j (4, 4)``: fixed transform from the previous moving joint's frame to joint ``j``'s frame,
  with every fixed joint in between folded in (the first one starts at the base link);
* ``M_j``: rotation by ``theta_j`` about ``axis_j`` (revolute) or translation by ``theta_j``
  along it (prismatic), expressed in joint ``j``'s frame;
* ``T_tail (4, 4)``: fixed joints from the last moving joint to the end link;
* ``theta_j = multiplier_j * q[variable_j] + offset_j``: mimic joints follow a master variable,
  ordinary joints have ``multiplier 1, offset 0`` and their own variable.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ManifoldError

JOINT_TYPES = ("revolute", "prismatic")


@dataclass
class ChainSpec:
    """Serial chain ``base_link -> end_link`` as arrays (see the module docstring for the model).

    Attributes:
        base_link, end_link: link names the chain runs between.
        joint_names: ``k`` moving joints along the path.
        joint_types: ``k`` entries from ``("revolute", "prismatic")``.
        origins: ``(k, 4, 4)`` fixed transforms ``O_j``.
        axes: ``(k, 3)`` unit joint axes in the joint frames.
        tail: ``(4, 4)`` fixed transform from the last moving joint's frame to the end link.
        variable: ``(k,)`` int, index of the variable driving each joint.
        multiplier, offset: ``(k,)`` mimic coefficients.
        variable_names: ``n`` names of the independent variables (the columns of ``q``).
        lower, upper: ``(n,)`` joint limits of the variables.
        periodic: ``(n,)`` bool, variables whose angle wraps to ``[-pi, pi]``.
    """

    base_link: str
    end_link: str
    joint_names: list[str]
    joint_types: list[str]
    origins: np.ndarray
    axes: np.ndarray
    tail: np.ndarray
    variable: np.ndarray
    multiplier: np.ndarray
    offset: np.ndarray
    variable_names: list[str]
    lower: np.ndarray
    upper: np.ndarray
    periodic: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.joint_names)
        if k == 0:
            raise ManifoldError(
                f"the chain {self.base_link!r} -> {self.end_link!r} has no moving joint; "
                "choose base and end links with at least one revolute or prismatic joint between them"
            )
        bad = [t for t in self.joint_types if t not in JOINT_TYPES]
        if bad:
            raise ManifoldError(f"unsupported joint types {bad}; supported: {JOINT_TYPES}")
        self.origins = np.asarray(self.origins, dtype=np.float64).reshape(k, 4, 4)
        axes = np.asarray(self.axes, dtype=np.float64).reshape(k, 3)
        norms = np.linalg.norm(axes, axis=1, keepdims=True)
        if np.any(norms < 1e-12):
            raise ManifoldError(f"joint axes must be nonzero, got {axes.tolist()}")
        self.axes = axes / norms
        self.tail = np.asarray(self.tail, dtype=np.float64).reshape(4, 4)
        self.variable = np.asarray(self.variable, dtype=np.int64).reshape(k)
        self.multiplier = np.asarray(self.multiplier, dtype=np.float64).reshape(k)
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(k)
        n = len(self.variable_names)
        self.lower = np.asarray(self.lower, dtype=np.float64).reshape(n)
        self.upper = np.asarray(self.upper, dtype=np.float64).reshape(n)
        self.periodic = np.asarray(self.periodic, dtype=bool).reshape(n)

    @property
    def n(self) -> int:
        """Number of independent variables (columns of ``q``)."""
        return len(self.variable_names)

    @property
    def is_direct(self) -> bool:
        """True when joint ``j`` is driven by variable ``j`` with no mimic coefficients."""
        k = len(self.joint_names)
        return bool(
            k == self.n
            and np.array_equal(self.variable, np.arange(k))
            and np.all(self.multiplier == 1.0)
            and np.all(self.offset == 0.0)
        )


def joint_limits(joint_type: str, lower: float | None, upper: float | None,
                 name: str = "?") -> tuple[float, float, bool]:
    """Limits and periodicity of one variable: ``(lower, upper, periodic)``.

    * continuous joints, and revolute joints without limits (missing, or pytorch-kinematics'
      ``lower == upper == 0``, its encoding of a continuous joint): ``[-pi, pi]``, periodic;
    * revolute joints whose range spans at least ``2 pi``: ``[-pi, pi]``, periodic (every angle is
      reachable, so wrapping loses nothing);
    * other revolute joints: their URDF limits, not periodic;
    * prismatic joints: their limits, or ``(-inf, inf)`` when none are given (``lower == upper == 0``
      included); never periodic. Random seeds for unlimited joints come from
      :meth:`~torch_manifold.TaskMap.seed_bounds`.

    Raises :class:`~torch_manifold.errors.ManifoldError` naming joint ``name`` when a revolute or
    prismatic joint has ``lower > upper``, or ``lower == upper`` other than ``0, 0`` (no motion range).
    """
    if joint_type not in ("continuous", "revolute", "prismatic"):
        raise ManifoldError(f"joint {name!r}: no limits for joint type {joint_type!r}")
    if lower is None or upper is None or joint_type == "continuous":
        return (-math.pi, math.pi, True) if joint_type != "prismatic" else (-math.inf, math.inf, False)
    lo, hi = float(lower), float(upper)
    if lo > hi or (lo == hi and lo != 0.0):
        raise ManifoldError(
            f"joint {name!r} has inverted or empty limits lower={lo} >= upper={hi}; "
            "fix the URDF (a continuous joint has no limits, a fixed joint has type 'fixed')"
        )
    if lo == hi:  # (0, 0): no range given (pytorch-kinematics' continuous joints)
        return (-math.pi, math.pi, True) if joint_type == "revolute" else (-math.inf, math.inf, False)
    if joint_type == "revolute" and hi - lo >= 2 * math.pi - 1e-9:
        return -math.pi, math.pi, True
    return lo, hi, False
