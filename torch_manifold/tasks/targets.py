"""Checks and conversions of user-given poses: positions, rotation matrices, quaternions, 4x4 matrices.

A rotation matrix is accepted when ``max |R^T R - I| <= tol`` and ``det R > 0``, with ``tol`` set by
the dtype the caller passed (:data:`ROTATION_TOLERANCE`: the round-off a rotation computed in
that precision carries); a reflection, a scaled or sheared block is refused with the measured
deviation. A quaternion must be finite and nonzero (it is normalised).
"""
from __future__ import annotations

import torch

from .. import so3
from ..errors import ManifoldError
from ..validation import check_finite

Tensor = torch.Tensor

ROTATION_TOLERANCE = {torch.float64: 1e-6, torch.float32: 1e-4, torch.float16: 1e-2, torch.bfloat16: 5e-2}
"""Largest ``|R^T R - I|`` entry accepted for a rotation matrix given in each dtype."""


def input_dtype(value, fallback: torch.dtype) -> torch.dtype:
    """Floating dtype of what the caller passed (a tensor or an array), else ``fallback``."""
    dtype = getattr(value, "dtype", None)
    if isinstance(dtype, torch.dtype):
        return dtype if dtype.is_floating_point else fallback
    if dtype is not None:  # numpy and other array types
        kind = getattr(dtype, "kind", "")
        size = getattr(dtype, "itemsize", 8)
        if kind == "f":
            return {2: torch.float16, 4: torch.float32}.get(size, torch.float64)
    return fallback


def check_rotation(R: Tensor, name: str, given: torch.dtype) -> None:
    """Raise unless every ``R: (B, 3, 3)`` is a rotation to the tolerance of the ``given`` dtype."""
    check_finite(R, name)
    if R.shape[0] == 0:
        return
    tol = ROTATION_TOLERANCE.get(given, ROTATION_TOLERANCE[torch.float64])
    try:
        eye = torch.eye(3, dtype=R.dtype, device=R.device)
        deviation = float((R.transpose(-1, -2) @ R - eye).abs().max())
        det = float(torch.linalg.det(R).min())
    except RuntimeError:  # traced under torch.func: values cannot be read
        return
    if deviation > tol or det <= 0:
        raise ManifoldError(
            f"{name} is not a rotation: max |R^T R - I| = {deviation:.1e} (tolerance {tol:.0e} for {given} input), "
            f"smallest det R = {det:.3g} (a rotation has R^T R = I and det R = +1; a reflection has det -1)"
        )


def split_homogeneous(H: Tensor, name: str, given: torch.dtype) -> tuple[Tensor, Tensor]:
    """Position ``(B, 3)`` and rotation ``(B, 3, 3)`` of checked homogeneous matrices ``H: (B, 4, 4)``."""
    check_finite(H, name)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=H.dtype, device=H.device)
    if not bool(torch.allclose(H[:, 3], bottom.expand(H.shape[0], 4))):
        raise ManifoldError(f"{name} matrix must be homogeneous: its last row must be [0, 0, 0, 1]")
    R = H[:, :3, :3]
    check_rotation(R, f"the rotation block of the {name} matrix", given)
    return H[:, :3, 3], R


def as_positions(position, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, bool]:
    """``(B, 3)`` positions and whether one ``(3,)`` was given."""
    p = torch.as_tensor(position, dtype=dtype, device=device)
    if p.shape[-1:] != (3,) or p.dim() > 2:
        raise ManifoldError(f"position must have shape (3,) or (B, 3), got {tuple(p.shape)}")
    check_finite(p, "position")
    return p.reshape(-1, 3), p.dim() == 1


def as_rotations(rotation, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, bool]:
    """Checked rotations ``(B, 3, 3)`` from matrices or ``(w, x, y, z)`` quaternions, and whether one was given."""
    given = input_dtype(rotation, dtype)
    rot = torch.as_tensor(rotation, dtype=dtype, device=device)
    if rot.shape[-2:] == (3, 3) and rot.dim() <= 3:
        R = rot.reshape(-1, 3, 3)
        check_rotation(R, "rotation", given)
        return R, rot.dim() == 2
    if rot.shape[-1:] == (4,) and rot.dim() <= 2:
        quat = rot.reshape(-1, 4)
        check_finite(quat, "rotation quaternion")
        if bool((quat.norm(dim=-1) < 1e-9).any()):
            raise ManifoldError("rotation quaternion must be nonzero")
        return so3.from_quaternion(quat), rot.dim() == 1
    raise ManifoldError(
        f"rotation must be (3, 3)/(B, 3, 3) matrices or (4,)/(B, 4) quaternions, got {tuple(rot.shape)}")
