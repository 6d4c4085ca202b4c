"""The atlas store: a zarr v3 group, its arrays, its attributes, and the chunk protocol.

:data:`LAYOUT` (below, also stored in the root attribute ``layout`` of every atlas) describes every array and
attribute so that a reader without this library (``zarr.open_group(path)``) can use the data.
:func:`create` makes an empty store, :func:`open_group` opens one, :func:`write_chunk` writes one chunk's rows and
then its completion marker, :func:`done_chunks` reads the markers, :func:`grow` appends positions.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ManifoldError
from .spec import FORMAT_VERSION, AtlasSpec

FORMAT = "torch-manifold-atlas"

LAYOUT = """\
torch-manifold atlas, format_version 1: a zarr v3 group.

P positions (voxel centres), O orientations, n joints, C = settings.max_components, S = settings.n_spread,
D = 3 for pose tasks (the task's value_dim for position tasks). Pose (p, o) is positions[p] with orientations[o].
Every per-position array is chunked along its first axis by `chunk` positions (chunk k holds positions
[k*chunk, (k+1)*chunk) and all their orientations: chunk * O poses), zstd-compressed; each zarr chunk is its own
object, so the workers of a build never write the same object.

Root attributes:
  format            "torch-manifold-atlas"
  format_version    1
  state             "creating" while the arrays are made, then "ready"
  arguments         what built it: task (class, repr, n, m, value_dim, sha256 of its tensors), criteria (name ->
                    repr), positions_sha256, n_positions, orientations_sha256, n_orientations, grid (lower, upper,
                    resolution or null), chunk, seed, settings (step, tol, proof_tol, n_guesses, max_components,
                    n_component_guesses, max_steps, n_spread, ascent), library_version
  criteria          list of criterion names (the groups under criteria/)
  joint_names       list of n names (or null)
  layout            this text

Arrays (fill value in brackets: what an unreached pose or an unwritten chunk holds):
  positions              (P, D)        float64  voxel centres (metres)
  orientations           (O, 3, 3)     float64  rotation matrices of the orientations (identity for position tasks)
  targets                (P, O, V)     float64  the task target of each pose (V = task value_dim; pose tasks:
                                                xyz + quaternion wxyz)
  reachable              (P, O)        bool     [false] a configuration reaching the pose was found and checked
  residual               (P, O)        float64  [nan] task residual norm at q (<= settings.proof_tol when reachable)
  q                      (P, O, n)     float64  [nan] the proof: a configuration at the pose, inside the limits
  n_components           (P, O)        int16    [0] components of the self-motion manifold found (<= C)
  component_length       (P, O, C)     float64  [nan] joint-space length (rad) of each component's samples
  n_samples              (P, O)        int32    [0] samples traced at the pose
  n_spread               (P, O)        int16    [0] rows of `spread` in use
  spread                 (P, O, S, n)  float64  [nan] spread samples (farthest-point order from q): warm starts
  criteria/<name>/value  (P, O)        float64  [nan] the criterion's best value on the manifold
  criteria/<name>/q      (P, O, n)     float64  [nan] the configuration of that value
  criteria/<name>/voxel_mean (P,)      float64  [nan] mean over the reached orientations of value
  criteria/<name>/voxel_max  (P,)      float64  [nan] max over the reached orientations of value
  voxel/reachability     (P,)          float64  [nan] reachability index: share of the O orientations reached (0..1)
  voxel/components_mean  (P,)          float64  [nan] mean n_components over the reached orientations
  voxel/length_mean      (P,)          float64  [nan] mean total manifold length over the reached orientations
  done                   (K,)          bool     [false] completion marker of chunk k (K = ceil(P / chunk)), one
                                                object per chunk, written after all of the chunk's rows

A chunk's rows are valid only where done[k] is true; a build resumes by computing the chunks not done.
"""
"""The store layout (module docstring)."""

POSE_ARRAYS = ("reachable", "residual", "q", "n_components", "component_length", "n_samples", "n_spread", "spread")
VOXEL_ARRAYS = ("voxel/reachability", "voxel/components_mean", "voxel/length_mean")


def array_specs(spec: AtlasSpec) -> dict[str, tuple[tuple[int, ...], str, Any]]:
    """``name -> (shape, dtype, fill value)`` of every chunked array of the layout."""
    P, O, n = spec.positions.shape[0], spec.orientations.shape[0], spec.task.n
    C, S = int(spec.settings["max_components"]), int(spec.settings["n_spread"])
    nan = float("nan")
    out: dict[str, tuple[tuple[int, ...], str, Any]] = {
        "reachable": ((P, O), "bool", False), "residual": ((P, O), "float64", nan),
        "q": ((P, O, n), "float64", nan), "n_components": ((P, O), "int16", 0),
        "component_length": ((P, O, C), "float64", nan), "n_samples": ((P, O), "int32", 0),
        "n_spread": ((P, O), "int16", 0), "spread": ((P, O, S, n), "float64", nan),
    }
    for name in VOXEL_ARRAYS:
        out[name] = ((P,), "float64", nan)
    for name in spec.criteria:
        out[f"criteria/{name}/value"] = ((P, O), "float64", nan)
        out[f"criteria/{name}/q"] = ((P, O, n), "float64", nan)
        out[f"criteria/{name}/voxel_mean"] = ((P,), "float64", nan)
        out[f"criteria/{name}/voxel_max"] = ((P,), "float64", nan)
    return out


def open_group(store, mode: str = "r"):
    """The zarr group at ``store`` (a path, an fsspec URL or a zarr store)."""
    import zarr
    try:
        return zarr.open_group(store, mode=mode)  # type: ignore[arg-type]
    except FileNotFoundError as err:
        raise ManifoldError(f"store {store!r}: no atlas there ({err})") from None


def is_ready(group) -> bool:
    """Whether the store's arrays were all made (``state == "ready"``) and it is an atlas of this format."""
    attrs = dict(group.attrs)
    if attrs.get("format") != FORMAT:
        return False
    if attrs.get("format_version") != FORMAT_VERSION:
        raise ManifoldError(f"store: format_version {attrs.get('format_version')!r}, this library reads "
                            f"{FORMAT_VERSION}")
    return attrs.get("state") == "ready"


def create(store, spec: AtlasSpec, targets: np.ndarray):
    """A new store for ``spec``: the attributes, the fixed arrays and every chunked array at its fill value."""
    group = open_group(store, mode="w")
    group.attrs.update({"format": FORMAT, "format_version": FORMAT_VERSION, "state": "creating"})
    _fixed(group, "positions", spec.positions, spec.chunk)
    _fixed(group, "orientations", spec.orientations, None)
    _fixed(group, "targets", targets, spec.chunk)
    for name, (shape, dtype, fill) in array_specs(spec).items():
        group.create_array(name, shape=shape, chunks=(spec.chunk,) + shape[1:], dtype=dtype, fill_value=fill)
    group.create_array("done", shape=(spec.n_chunks,), chunks=(1,), dtype="bool", fill_value=False)
    group.attrs.update({"arguments": spec.arguments(), "criteria": list(spec.criteria), "layout": LAYOUT,
                        "joint_names": _joint_names(spec.task), "state": "ready"})
    return group


def _fixed(group, name: str, data: np.ndarray, chunk: int | None):
    chunks = data.shape if chunk is None else (chunk,) + data.shape[1:]
    arr = group.create_array(name, shape=data.shape, chunks=chunks, dtype=data.dtype, fill_value=0)
    arr[...] = data
    return arr


def grow(group, spec: AtlasSpec, targets: np.ndarray, old_p: int) -> None:
    """Append the positions ``old_p:`` of ``spec`` to a store holding its first ``old_p`` (arrays resized; the
    last old chunk, when it was partial, is marked not done so it is computed again with its new rows)."""
    P = spec.positions.shape[0]  # idempotent: a grow killed half-way is done again by the next build
    for name in ("positions", "targets"):
        arr = group[name]
        arr.resize((P,) + arr.shape[1:])
        arr[old_p:] = (spec.positions if name == "positions" else targets)[old_p:]
    for name in array_specs(spec):
        arr = group[name]
        arr.resize((P,) + arr.shape[1:])
    done = group["done"]
    old_k = done.shape[0]
    done.resize((spec.n_chunks,))
    if old_p % spec.chunk:
        done[old_k - 1] = False
    group.attrs.update({"arguments": spec.arguments()})


def write_chunk(group, spec: AtlasSpec, index: int, rows: dict[str, np.ndarray]) -> None:
    """Write chunk ``index``'s rows into every array (concurrently), then, once all are written, its marker
    (``done[index] = True``)."""
    import asyncio

    from zarr.core.sync import sync
    start, stop = spec.chunk_range(index)
    names = list(array_specs(spec))
    values = [rows[name] for name in names]  # every row present before anything is written
    arrays = [group[name]._async_array for name in names]

    async def write_all() -> None:
        await asyncio.gather(*[a.setitem(slice(start, stop), v) for a, v in zip(arrays, values)])

    sync(write_all())
    group["done"][index] = True


def done_chunks(group) -> np.ndarray:
    """``(K,)`` bool: the chunks whose marker is written (an unreadable marker object counts as not done)."""
    done = group["done"]
    try:
        return np.asarray(done[:], dtype=bool)
    except Exception:  # a torn marker object on a store without atomic writes: read them one by one
        out = np.zeros(done.shape[0], dtype=bool)
        for k in range(done.shape[0]):
            try:
                out[k] = bool(done[k])
            except Exception:
                out[k] = False
        return out


def _joint_names(task) -> list[str] | None:
    names = getattr(getattr(task, "chain", None), "joint_names", None)
    return [str(n) for n in names] if names is not None else None


__all__ = ["LAYOUT", "FORMAT", "POSE_ARRAYS", "VOXEL_ARRAYS", "array_specs", "open_group", "is_ready", "create",
           "grow", "write_chunk", "done_chunks"]
