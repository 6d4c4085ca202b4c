"""Optional pinocchio backend: FK and the frame Jacobian of one chain, one configuration per call.

pinocchio (PyPI ``pin``, the ``[fast]`` extra) computes forward kinematics and a frame Jacobian in
compiled code with almost no per-call overhead, which makes it the faster choice for one or a few
configurations on the CPU; the batched torch path (:class:`~torch_manifold.kinematics.CompiledChain`)
stays the reference and the only path for autograd, ``torch.func``, CUDA and float32.

:class:`PinocchioChain` reads the same URDF text as the :class:`~torch_manifold.kinematics.ChainSpec`
it mirrors and reduces it to that chain:

* every joint that is not a moving joint of ``base_link -> end_link`` (fingers beyond the end
  link, side branches, joints above the base) is locked at its neutral value with
  ``pinocchio.buildReducedModel``;
* mimic joints are read as ordinary joints (``mimic=False``) and driven from their master variable
  as ``theta = multiplier * q[master] + offset``; their Jacobian column is added to the master's;
* continuous joints (``nq = 2`` in pinocchio) get ``(cos theta, sin theta)``;
* a base link that is not the root: poses and Jacobians are re-expressed in the base-link frame
  (the joints above it are locked, so its placement is a constant);
* the end link is a pinocchio frame.
"""
from __future__ import annotations

import importlib.util

import numpy as np

from ..errors import ManifoldError
from .spec import ChainSpec


def pinocchio_available() -> bool:
    """Whether ``import pinocchio`` would succeed (checked without importing it)."""
    return importlib.util.find_spec("pinocchio") is not None


def _frame_id(model, name: str) -> int:
    import pinocchio as pin

    if model.existFrame(name, pin.BODY):
        return int(model.getFrameId(name, pin.BODY))
    if model.existFrame(name):
        return int(model.getFrameId(name))
    raise ManifoldError(f"pinocchio's model of this URDF has no frame {name!r}")


def _check_urdfdom_rules(urdf_text: str) -> None:
    """Refuse, before pinocchio prints urdfdom's complaint to stderr, what its URDF parser rejects."""
    import xml.etree.ElementTree as ET

    for joint in ET.fromstring(urdf_text).iter("joint"):
        kind = joint.get("type")
        if kind in ("revolute", "prismatic") and joint.find("limit") is None:
            raise ManifoldError(f"pinocchio cannot read this URDF: joint {joint.get('name')!r} ({kind}) has no "
                                "<limit>, which its URDF parser (urdfdom) requires")


class PinocchioChain:
    """``base_link -> end_link`` of a URDF as a reduced pinocchio model.

    Args:
        urdf_text: the URDF XML the spec was read from.
        spec: the chain (:func:`~torch_manifold.kinematics.spec_from_urdf` of the same text).

    Raises :class:`~torch_manifold.errors.ManifoldError` when pinocchio cannot read the URDF
    (e.g. a prismatic joint without ``<limit>``, which urdfdom rejects) or when its model of the
    chain does not have the spec's joints. ``ImportError`` when pinocchio is not installed.
    """

    def __init__(self, urdf_text: str, spec: ChainSpec) -> None:
        import pinocchio as pin

        self._pin = pin
        _check_urdfdom_rules(urdf_text)
        try:
            full = pin.buildModelFromXML(urdf_text)
        except Exception as err:  # pinocchio raises ValueError/RuntimeError with urdfdom's text
            raise ManifoldError(f"pinocchio cannot read this URDF: {str(err).splitlines()[0]}") from None
        moving = set(spec.joint_names)
        missing = moving - set(full.names)
        if missing:
            raise ManifoldError(f"pinocchio's model lacks the chain joints {sorted(missing)}")
        lock = [i for i in range(1, full.njoints) if full.names[i] not in moving]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        self.model, self.data = model, model.createData()
        self._placements = self.data.oMf  # a view of data's frame placements, updated in place
        self.n = spec.n
        self._end = _frame_id(model, spec.end_link)
        self._setup_configuration(spec)
        self._setup_base(spec)
        self.frame = self._make_frame()
        """``frame(q_pin (nq,)) -> (H (4, 4), J (6, n))``: end pose and geometric Jacobian of one configuration,
        in the base-link frame, Jacobian rows ``[linear; angular]`` (as ``CompiledChain.fk_and_jacobian``)."""

    def _setup_configuration(self, spec: ChainSpec) -> None:
        """Maps ``q (n,) -> theta (k,) -> pinocchio q (nq,)`` and ``J (6, nv) -> J (6, n)``."""
        model = self.model
        ids = [model.getJointId(name) for name in spec.joint_names]
        idx_q = np.array([model.joints[i].idx_q for i in ids])
        idx_v = np.array([model.joints[i].idx_v for i in ids])
        wide = np.array([model.joints[i].nq == 2 for i in ids])  # continuous joints: (cos, sin)
        self._variable, self._multiplier, self._offset = spec.variable, spec.multiplier, spec.offset
        self._direct_theta = spec.is_direct
        self._q1_at, self._q1_from = idx_q[~wide], np.flatnonzero(~wide)
        self._q2_at, self._q2_from = idx_q[wide], np.flatnonzero(wide)
        self._nq = model.nq
        self._one_column = model.nv == 1  # pinocchio returns a (6, 1) Jacobian as a vector
        in_order = bool(np.array_equal(idx_q, np.arange(len(ids))))
        self._q_is_theta = (not wide.any()) and model.nq == len(ids) and in_order
        select = np.zeros((model.nv, spec.n))
        np.add.at(select, (idx_v, spec.variable), spec.multiplier)
        self._select = None if np.array_equal(select, np.eye(model.nv, spec.n)) and model.nv == spec.n else select

    def _setup_base(self, spec: ChainSpec) -> None:
        """Constant placement of the base link in pinocchio's world (identity when it is the root)."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        placement = self.data.oMf[_frame_id(self.model, spec.base_link)].homogeneous.copy()
        self._base_identity = bool(np.array_equal(placement, np.eye(4)))
        self._base_inverse = None if self._base_identity else np.linalg.inv(placement)
        block = np.zeros((6, 6))
        block[:3, :3] = block[3:, 3:] = placement[:3, :3].T
        self._base_block = block

    def configurations(self, q: np.ndarray) -> np.ndarray:
        """pinocchio configurations ``(B, nq)`` of our variables ``q: (B, n)``."""
        theta = q if self._direct_theta else q[:, self._variable] * self._multiplier + self._offset
        if self._q_is_theta:
            return theta
        out = np.empty((q.shape[0], self._nq))
        out[:, self._q1_at] = theta[:, self._q1_from]
        wide = theta[:, self._q2_from]
        out[:, self._q2_at] = np.cos(wide)
        out[:, self._q2_at + 1] = np.sin(wide)
        return out

    def _make_frame(self):
        """The per-configuration kernel ``frame``, with its constants bound (one Python call per row)."""
        pin = self._pin
        compute, model, data, end = pin.computeFrameJacobian, self.model, self.data, self._end
        world, placements = pin.LOCAL_WORLD_ALIGNED, self._placements
        if self._base_identity and self._select is None and not self._one_column:
            def frame(q_pin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                J = compute(model, data, q_pin, end, world)
                return placements[end].homogeneous, J
            return frame
        base_inverse, base_block, select, nv = self._base_inverse, self._base_block, self._select, model.nv

        def general_frame(q_pin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            J = compute(model, data, q_pin, end, world).reshape(6, nv)  # nv = 1 comes back as a vector
            H = placements[end].homogeneous
            if base_inverse is not None:
                H, J = np.dot(base_inverse, H), np.dot(base_block, J)
            return H, (J if select is None else np.dot(J, select))
        return general_frame

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End poses ``(B, 4, 4)`` and Jacobians ``(B, 6, n)`` of ``q: (B, n)`` (a loop over rows)."""
        q_pin = self.configurations(np.asarray(q, dtype=np.float64).reshape(-1, self.n))
        T = np.empty((q_pin.shape[0], 4, 4))
        J = np.empty((q_pin.shape[0], 6, self.n))
        for i, row in enumerate(q_pin):
            T[i], J[i] = self.frame(row)
        return T, J
