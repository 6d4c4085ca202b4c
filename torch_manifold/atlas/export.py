"""HDF5 export in Reuleaux's reachability-map layout (for ROS users' tools), written with h5py.

The file holds (as Reuleaux's ``map_creator`` writes it):

* ``/Spheres/sphere_dataset`` ``(S, 4)`` float64: ``x, y, z, reachability index in percent (0..100)`` of every
  voxel with at least one reached orientation, with attribute ``Resolution`` (float32, ``(1,)``: the grid's
  resolution, or the median nearest-neighbour spacing of given positions);
* ``/Poses/poses_dataset`` ``(M, 10)`` float32: ``sphere x, y, z, pose x, y, z, qx, qy, qz, qw`` of every reached
  pose (quaternion in ROS's ``x, y, z, w`` order). Reuleaux puts a pose on a small sphere around the voxel centre;
  an atlas pose *is* at the voxel centre, so ``pose x, y, z`` equals ``sphere x, y, z`` here.

Besides, ``/Atlas`` holds what Reuleaux has no place for (ignored by its readers): ``q`` ``(M, n)`` float64 the
proof configuration of each row of ``/Poses``, ``n_components`` ``(M,)`` and the attribute ``arguments`` (JSON).
Position tasks of 2-D positions are written with ``z = 0`` and the identity orientation.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ManifoldError
from .atlas import Atlas
from .poses import rotation_to_quaternion_xyzw


def export_hdf5(atlas: Atlas, path: str | Path) -> Path:
    """Write ``atlas`` (its done chunks) to ``path`` in Reuleaux's layout (module docstring); returns the path."""
    try:
        import h5py  # type: ignore[import-untyped]
    except ImportError:
        raise ManifoldError("the HDF5 export needs h5py: pip install 'torch-manifold[atlas]'") from None
    pos = _xyz(atlas.positions)
    ri = atlas.reachability()
    keep = np.flatnonzero(np.nan_to_num(ri) > 0)
    spheres = np.concatenate([pos[keep], 100.0 * ri[keep, None]], axis=1).astype(np.float64)
    p_idx, o_idx = np.nonzero(atlas.reachable)
    quat = rotation_to_quaternion_xyzw(atlas.orientations)
    poses = np.concatenate([pos[p_idx], pos[p_idx], quat[o_idx]], axis=1).astype(np.float32)
    path = Path(path)
    with h5py.File(path, "w") as f:
        ds = f.create_group("Spheres").create_dataset("sphere_dataset", data=spheres.reshape(-1, 4))
        ds.attrs.create("Resolution", np.array([_resolution(atlas)], dtype=np.float32))
        f.create_group("Poses").create_dataset("poses_dataset", data=poses.reshape(-1, 10), chunks=True,
                                               maxshape=(None, 10), compression="gzip")
        extra = f.create_group("Atlas")
        extra.create_dataset("q", data=atlas.q[p_idx, o_idx].reshape(-1, atlas.q.shape[-1]))
        extra.create_dataset("n_components", data=atlas.n_components[p_idx, o_idx])
        extra.attrs["arguments"] = json.dumps(atlas.arguments)
    return path


def _xyz(positions: np.ndarray) -> np.ndarray:
    if positions.shape[1] == 3:
        return positions
    out = np.zeros((positions.shape[0], 3))
    out[:, :positions.shape[1]] = positions[:, :3]
    return out


def _resolution(atlas: Atlas) -> float:
    if atlas.grid is not None:
        return float(atlas.grid.resolution)
    pts = atlas.positions
    if pts.shape[0] < 2:
        return 0.0
    d = np.sqrt(((pts[:, None] - pts[None]) ** 2).sum(-1)) if pts.shape[0] <= 2000 else None
    if d is None:  # pragma: no cover - large scattered sets: a sample
        sub = pts[:: max(1, pts.shape[0] // 2000)]
        d = np.sqrt(((sub[:, None] - sub[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


__all__ = ["export_hdf5"]
