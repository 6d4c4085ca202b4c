"""Where an atlas looks: the positions (a :class:`Grid` or given rows) and the orientations (given or a pattern).

* :class:`Grid` ``(lower, upper, resolution)``: voxel centres ``lower + i * resolution`` for every ``i`` with the
  centre at most ``upper`` (a half-resolution tolerance keeps ``upper`` itself when it lies on the lattice), in
  C order (the last axis fastest); :meth:`Grid.index_of` is the nearest voxel by arithmetic.
* :func:`orientation_pattern` ``(count,) -> (count, 3, 3)``: Reuleaux's kind of pattern, ``a`` azimuths
  ``phi_i = 2 pi i / a`` times ``e`` elevations ``theta_j = pi j / e`` (``e = round(sqrt(count / 2))``,
  ``a = ceil(count / e)``, the first ``count`` kept), each ``R = Rz(phi) Ry(pi / 2 + theta)``; ``count = 50`` is
  Reuleaux's default (10 x 5). The rotations are distinct, their approach axes (``R[:, 2]``) are not all: an
  elevation pair mirrored by ``phi + pi`` shares one (30 distinct axes of 50), as in Reuleaux's pattern.
* :func:`check_positions`, :func:`check_orientations`: the checked float64 arrays, or a ``ManifoldError`` naming
  the argument (NaN, shape, not a rotation).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ManifoldError

ROTATION_TOLERANCE = 1e-6
"""Largest ``|R^T R - I|`` and ``|det R - 1|`` an orientation may have."""


@dataclass(frozen=True)
class Grid:
    """A regular lattice of voxel centres.

    Args:
        lower, upper: ``(D,)`` corners (metres), ``lower <= upper``.
        resolution: voxel edge (metres, > 0).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    resolution: float

    def __post_init__(self) -> None:
        lo = _finite_vector(self.lower, "Grid lower")
        hi = _finite_vector(self.upper, "Grid upper")
        if lo.shape != hi.shape:
            raise ManifoldError(f"Grid lower {lo.shape} and upper {hi.shape} must have the same length")
        if bool((hi < lo).any()):
            raise ManifoldError(f"Grid upper {hi.tolist()} must be >= lower {lo.tolist()} on every axis")
        res = float(self.resolution)
        if not math.isfinite(res) or res <= 0:
            raise ManifoldError(f"Grid resolution must be finite and > 0, got {self.resolution!r}")
        object.__setattr__(self, "lower", tuple(float(v) for v in lo))
        object.__setattr__(self, "upper", tuple(float(v) for v in hi))
        object.__setattr__(self, "resolution", res)

    @property
    def shape(self) -> tuple[int, ...]:
        """Voxels per axis."""
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        return tuple(int(s) for s in np.floor((hi - lo) / self.resolution + 0.5).astype(int) + 1)

    @property
    def size(self) -> int:
        """Number of voxels."""
        return int(np.prod(self.shape))

    def positions(self) -> np.ndarray:
        """``(size, D)`` voxel centres, C order (last axis fastest)."""
        axes = [lo + self.resolution * np.arange(k) for lo, k in zip(self.lower, self.shape)]
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.reshape(-1) for m in mesh], axis=-1).astype(np.float64)

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """``(B,)`` flat index of the nearest voxel of each row of ``points (B, D)`` (clipped to the grid)."""
        ijk = np.rint((np.asarray(points, dtype=np.float64) - np.asarray(self.lower)) / self.resolution)
        ijk = np.clip(ijk, 0, np.asarray(self.shape) - 1).astype(np.int64)
        return np.ravel_multi_index(tuple(ijk.T), self.shape)


def _finite_vector(values, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size == 0 or not np.isfinite(arr).all():
        raise ManifoldError(f"{name} must be a non-empty finite vector, got {values!r}")
    return arr


def check_positions(positions, dim: int) -> tuple[np.ndarray, Grid | None]:
    """``(P, dim)`` float64 positions from a :class:`Grid` or an array, and the grid (None for given rows).

    Raises:
        ManifoldError: wrong shape, no rows, or non-finite values (the message names ``positions``).
    """
    if isinstance(positions, Grid):
        if len(positions.lower) != dim:
            raise ManifoldError(f"positions: the Grid has {len(positions.lower)} axes, the task's positions {dim}")
        return positions.positions(), positions
    arr = np.asarray(positions.detach().cpu() if hasattr(positions, "detach") else positions, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim or arr.shape[0] == 0:
        raise ManifoldError(f"positions must have shape (P, {dim}) with P >= 1, got {tuple(arr.shape)}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ManifoldError(f"positions has non-finite (NaN or inf) rows {np.flatnonzero(bad)[:8].tolist()}")
    return np.ascontiguousarray(arr), None


def check_orientations(orientations, needs_orientation: bool) -> np.ndarray:
    """``(O, 3, 3)`` float64 rotations from a count (:func:`orientation_pattern`), ``(O, 3, 3)`` matrices or None.

    A task without an orientation (a position task) takes ``None`` (or 1): one identity row.

    Raises:
        ManifoldError: a count < 1, a wrong shape, non-finite entries or a matrix that is not a rotation, an
            orientation given to a position task, or none given to a task that needs one.
    """
    if orientations is None or (not needs_orientation and _is_int(orientations) and int(orientations) == 1):
        if needs_orientation:
            raise ManifoldError("orientations: this task needs orientations, an (O, 3, 3) array or a count")
        return np.eye(3)[None].copy()
    if not needs_orientation:
        raise ManifoldError("orientations: this task has no orientation; pass None")
    if _is_int(orientations):
        return orientation_pattern(int(orientations))
    arr = np.asarray(orientations.detach().cpu() if hasattr(orientations, "detach") else orientations,
                     dtype=np.float64)
    if arr.ndim == 2 and arr.shape == (3, 3):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (3, 3) or arr.shape[0] == 0:
        raise ManifoldError(f"orientations must have shape (O, 3, 3) with O >= 1, or be a count; "
                            f"got {tuple(arr.shape)}")
    if not np.isfinite(arr).all():
        raise ManifoldError("orientations has non-finite (NaN or inf) entries")
    ortho = np.abs(np.einsum("oji,ojk->oik", arr, arr) - np.eye(3)).max(axis=(1, 2))
    det = np.abs(np.linalg.det(arr) - 1.0)
    bad = np.flatnonzero((ortho > ROTATION_TOLERANCE) | (det > ROTATION_TOLERANCE))
    if bad.size:
        raise ManifoldError(f"orientations rows {bad[:8].tolist()} are not rotation matrices "
                            f"(orthonormal, det +1, to {ROTATION_TOLERANCE})")
    return np.ascontiguousarray(arr)


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def orientation_pattern(count: int) -> np.ndarray:
    """``(count, 3, 3)``: ``a`` azimuths x ``e`` elevations, ``R = Rz(phi) Ry(pi/2 + theta)`` (module docstring)."""
    if count < 1:
        raise ManifoldError(f"orientations: a count must be >= 1, got {count}")
    e = max(1, int(round(math.sqrt(count / 2.0))))
    a = int(math.ceil(count / e))
    rows = []
    for i in range(a):
        phi = 2.0 * math.pi * i / a
        for j in range(e):
            rows.append(_rz(phi) @ _ry(0.5 * math.pi + math.pi * j / e))
    return np.stack(rows[:count]).astype(np.float64)


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


__all__ = ["Grid", "orientation_pattern", "check_positions", "check_orientations", "ROTATION_TOLERANCE"]
