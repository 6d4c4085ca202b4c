"""Workspace atlas: where a redundant robot reaches a task, and how freely, stored as a resumable zarr map.

For every pose of ``positions x orientations`` (a :class:`Grid` of voxels times an orientation pattern like
Reuleaux's), :func:`build_atlas` traces the self-motion manifold and stores: reachable, with an exact configuration
as proof (its residual checked); the number of components and each one's length; each criterion's best value and
configuration (:mod:`torch_manifold.redundancy`); up to 16 spread samples for warm starts; per voxel the
reachability index (share of orientations reached) and capability measures. ::

    atlas = build_atlas(panda, Grid((-0.9, -0.9, -0.4), (0.9, 0.9, 1.3), 0.08), 50, "panda.atlas",
                        criteria=[Manipulability(panda)], workers=2)
    atlas.reachability(), atlas.lookup([0.5, 0.0, 0.4]), atlas.seeds([0.5, 0.0, 0.4], R)

Modules, one job each: :mod:`.grid` (positions, orientation pattern, input checks), :mod:`.poses` (targets of
poses, the task's fingerprint), :mod:`.spec` (what a build computes; the arguments a resume compares),
:mod:`.record` (one chunk's values), :mod:`.layout` (the zarr layout, documented in :data:`LAYOUT`, and the chunk
protocol), :mod:`.engines` (local, process pool, Ray), :mod:`.build` (:func:`build_atlas`), :mod:`.atlas`
(:class:`Atlas`, the queries), :mod:`.export` (HDF5 in Reuleaux's layout), :mod:`.cli` (``torch-manifold atlas``).
Needs the ``[atlas]`` extra (zarr >= 3, h5py, ray).
"""
from .atlas import Atlas, PoseRecord, open_atlas
from .build import DEFAULT_CHUNK, build_atlas
from .export import export_hdf5
from .grid import Grid, orientation_pattern
from .layout import LAYOUT
from .spec import DEFAULT_SETTINGS

__all__ = ["build_atlas", "Atlas", "PoseRecord", "open_atlas", "Grid", "orientation_pattern", "export_hdf5",
           "LAYOUT", "DEFAULT_SETTINGS", "DEFAULT_CHUNK"]
