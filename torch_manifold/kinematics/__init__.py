"""Compiled serial-chain kinematics: exact, batched, out-of-place FK and geometric Jacobians.

* :class:`ChainSpec`: a source-independent description of a chain (numpy float64);
* :func:`spec_from_urdf` / :func:`spec_from_pk`: read one from a URDF or a pytorch-kinematics chain;
  :func:`tip_links` lists a URDF's candidate end links;
* :class:`CompiledChain`: the ``nn.Module`` computing ``forward_kinematics`` and ``fk_and_jacobian``;
  :class:`NumpyChain` is its ``fk_and_jacobian`` on float64 numpy arrays (the samplers' array loops) and
  :class:`NumbaChain` the same compiled by numba (``[fast]``; :func:`numba_available`);
* :class:`OrientationError`: ``log(R R*^T)`` and its Jacobian, fused (used by ``ChainTask``);
* :class:`PinocchioChain`: the same chain as a reduced pinocchio model, for the optional
  small-batch backend (``pip install 'torch-manifold[fast]'``; :func:`pinocchio_available`).
"""
from .compiled import WIDE_BATCH, CompiledChain
from .numba_chain import NumbaChain, numba_available
from .numpy_chain import NumpyChain
from .orientation import OrientationError
from .pinocchio_chain import PinocchioChain, pinocchio_available
from .pk_source import serial_chain, spec_from_pk
from .spec import ChainSpec, joint_limits
from .urdf_source import load_urdf, read_urdf_text, spec_from_urdf, tip_links

__all__ = [
    "CompiledChain",
    "WIDE_BATCH",
    "NumpyChain",
    "NumbaChain",
    "numba_available",
    "OrientationError",
    "PinocchioChain",
    "pinocchio_available",
    "ChainSpec",
    "spec_from_urdf",
    "spec_from_pk",
    "serial_chain",
    "load_urdf",
    "read_urdf_text",
    "tip_links",
    "joint_limits",
]
