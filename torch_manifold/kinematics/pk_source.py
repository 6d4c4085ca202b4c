"""Read a serial chain out of a pytorch-kinematics ``Chain``/``SerialChain``.

pytorch-kinematics stores joint origins as parsed from the URDF in float32, so a chain compiled
from it is only as exact as those origins (~1e-7 m); prefer :func:`spec_from_urdf` when the URDF
is at hand. Its mimic joints are independent variables (pytorch-kinematics ignores ``<mimic>``),
and a continuous joint's limits ``(0, 0)`` are read as "unlimited, periodic".
"""
from __future__ import annotations

import numpy as np

from ..errors import ManifoldError, ManifoldTypeError
from .spec import ChainSpec, joint_limits


def _matrix(transform) -> np.ndarray:
    if transform is None:
        return np.eye(4)
    return transform.get_matrix().detach().cpu().double().numpy().reshape(4, 4)


def serial_chain(chain, end_link: str | None = None, base_link: str | None = None):
    """A ``pk.SerialChain`` from ``chain`` (itself when already serial and no links are given).

    Raises ``ValueError`` listing the chain's frames when a link name is unknown.
    """
    import pytorch_kinematics as pk

    if not isinstance(chain, pk.Chain):
        raise ManifoldTypeError(f"expected a pytorch_kinematics Chain, got {type(chain).__name__}")
    if end_link is None and base_link is None:
        if isinstance(chain, pk.SerialChain):
            return chain
        raise ManifoldError(
            f"a branched pytorch-kinematics Chain needs end_link=; frames: {chain.get_frame_names(exclude_fixed=False)}"
        )
    frames = chain.get_frame_names(exclude_fixed=False)
    for role, link in (("end_link", end_link), ("base_link", base_link)):
        if link is not None and link not in frames:
            raise ManifoldError(f"unknown {role} {link!r}; available links: {frames}")
    if end_link is None:
        end_link = chain._serial_frames[-1].name if isinstance(chain, pk.SerialChain) else None
    try:
        return pk.SerialChain(chain, end_link, base_link or "", dtype=chain.dtype, device=chain.device)
    except Exception as err:  # pk raises assorted errors for a bad pair of frames
        raise ManifoldError(f"no serial chain from {base_link!r} to {end_link!r} ({err}); frames: {frames}") from None


def spec_from_pk(chain, end_link: str | None = None, base_link: str | None = None) -> ChainSpec:
    """:class:`ChainSpec` of a pytorch-kinematics chain, joints in pk's serial order."""
    serial = serial_chain(chain, end_link, base_link)
    frames = serial._serial_frames
    origins, axes, types, names, lower, upper, periodic = [], [], [], [], [], [], []
    acc = np.eye(4)
    for i, frame in enumerate(frames):
        # pk frame transform: link.offset @ joint.offset @ motion(theta); the root frame is the base
        local = np.eye(4) if i == 0 else _matrix(frame.link.offset) @ _matrix(frame.joint.offset)
        acc = acc @ local
        joint = frame.joint
        if joint.joint_type == "fixed":
            continue
        origins.append(acc)
        acc = np.eye(4)
        axes.append(joint.axis.detach().cpu().double().numpy())
        types.append(joint.joint_type)
        names.append(joint.name)
        lim = joint.limits
        lim_lower, lim_upper = lim if lim is not None else (None, None)
        lo, hi, per = joint_limits(joint.joint_type, lim_lower, lim_upper, joint.name)
        lower.append(lo)
        upper.append(hi)
        periodic.append(per)
    k = len(names)
    return ChainSpec(
        base_link=frames[0].name, end_link=frames[-1].name, joint_names=names, joint_types=types,
        origins=np.array(origins).reshape(-1, 4, 4), axes=np.array(axes).reshape(-1, 3), tail=acc,
        variable=np.arange(k), multiplier=np.ones(k), offset=np.zeros(k), variable_names=list(names),
        lower=np.array(lower), upper=np.array(upper), periodic=np.array(periodic),
    )
