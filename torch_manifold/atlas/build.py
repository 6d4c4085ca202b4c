"""``build_atlas``: compute (or resume, or extend) a workspace atlas into a store.

A build checks its input, makes the store (or opens it and compares the stored arguments), computes the chunks
whose marker is missing with the chosen engine (:mod:`.engines`) and returns the :class:`~.atlas.Atlas`. Killed at
any moment and started again with the same arguments, it computes only the chunks not done and ends with the same
content as an uninterrupted build (every pose has its own seed; a chunk's rows are written before its marker).
"""
from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any, Callable

import numpy as np

from ..errors import ManifoldError, ManifoldTypeError
from ..tasks.base import TaskMap
from . import layout
from .atlas import Atlas
from .engines import ENGINES, check_workers, run
from .grid import Grid, check_orientations, check_positions
from .poses import needs_orientation, position_dim, targets_of
from .spec import AtlasSpec, differing, make_settings, named_criteria

DEFAULT_CHUNK = 8
"""Positions per chunk (a chunk holds ``chunk * O`` poses: 400 at Reuleaux's 50 orientations)."""


def build_atlas(task: TaskMap, positions: np.ndarray | Grid, orientations: np.ndarray | int | None, store, *,
                criteria: Sequence[Callable] | dict[str, Callable] = (), engine: str = "local",
                workers: int | None = None, chunk: int = DEFAULT_CHUNK, seed: int = 0,
                settings: dict[str, Any] | None = None, address: str | None = None,
                progress: bool = False) -> Atlas:
    """Build the atlas of ``task`` over ``positions x orientations`` into ``store`` (resuming what is there).

    Args:
        task: the task map (a pose task such as ``robots.load("panda", kind="pose")``, or a position task such as
            the planar arm).
        positions: ``(P, D)`` voxel centres or a :class:`~.grid.Grid` (``D = 3`` for tasks with an orientation,
            ``task.value_dim`` for position tasks).
        orientations: ``(O, 3, 3)`` rotations, a count (:func:`~.grid.orientation_pattern`, Reuleaux's azimuth x
            elevation pattern; 50 is its default) or None for a position task.
        store: a folder path, fsspec URL or zarr store (zarr v3).
        criteria: ``q (B, n) -> (B,)`` criteria (larger is better), a sequence (named by class) or ``name -> c``.
        engine: ``"local"`` or ``"ray"`` (:mod:`.engines`); the same values from both.
        workers: processes (local) or CPUs of a local Ray cluster; None: in this process (local), all CPUs (ray).
        chunk: positions per chunk (the unit of work, of writing and of resuming).
        seed: the build's seed (pose ``(p, o)`` uses :func:`~.spec.pose_seed`).
        settings: per-pose settings overriding :data:`~.spec.DEFAULT_SETTINGS`.
        address: the Ray cluster to join (``ray.init(address=...)``); None starts a local one.
        progress: a progress bar (tqdm, if installed; else one line per chunk on stderr) with poses/s and time left.

    Returns:
        The :class:`~.atlas.Atlas` of the store; its ``build_report`` has this run's ``chunks_computed``,
        ``poses_computed``, ``seconds`` (wall), ``chunk_seconds`` (the workers' time inside chunks, summed),
        ``chunk_cpu_seconds`` (their threads' CPU time inside chunks, summed: the work itself on a shared machine)
        and ``peak_rss_per_worker`` (bytes).

    Raises:
        ManifoldError: bad input (NaN or wrongly shaped positions, orientations that are not rotations, a bad
            chunk, engine, workers or setting), or a store built with other arguments (the message names them).
    """
    if not isinstance(task, TaskMap):
        raise ManifoldTypeError(f"task must be a TaskMap, got {type(task).__name__}")
    if engine not in ENGINES:
        raise ManifoldError(f"engine must be one of {ENGINES}, got {engine!r}")
    workers = check_workers(workers)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ManifoldError(f"chunk must be an int >= 1, got {chunk!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ManifoldError(f"seed must be an int, got {seed!r}")
    pos, grid = check_positions(positions, position_dim(task))
    rot = check_orientations(orientations, needs_orientation(task))
    spec = AtlasSpec(task=task, criteria=named_criteria(criteria), positions=pos, orientations=rot,
                     chunk=int(chunk), seed=int(seed), settings=make_settings(settings),
                     grid=None if grid is None else {"lower": list(grid.lower), "upper": list(grid.upper),
                                                     "resolution": grid.resolution})
    group = _prepare(store, spec)
    missing = [int(k) for k in np.flatnonzero(~layout.done_chunks(group))]
    bar = _Progress(len(missing) * spec.chunk * rot.shape[0], progress)
    t0 = time.perf_counter()
    busy = [0.0, 0.0]

    def done(index: int, poses: int, seconds: float, cpu: float) -> None:
        busy[0] += seconds
        busy[1] += cpu
        bar.update(index, poses, seconds)

    rss = run(engine, store, spec, missing, workers, address, done) if missing else []
    bar.close()
    atlas = Atlas.open(store)
    atlas.build_report = {"engine": engine, "workers": workers, "chunks_computed": len(missing),
                          "poses_computed": int(sum(min(spec.chunk, pos.shape[0] - k * spec.chunk)
                                                    for k in missing) * rot.shape[0]),
                          "seconds": time.perf_counter() - t0, "chunk_seconds": busy[0],
                          "chunk_cpu_seconds": busy[1],
                          "peak_rss_per_worker": max(rss, default=0)}
    return atlas


def _prepare(store, spec: AtlasSpec):
    """The store's group, made for ``spec``, or checked against it (and grown when ``spec`` appends positions)."""
    try:
        group = layout.open_group(store, mode="r+")
        ready = layout.is_ready(group)
    except (ManifoldError, FileNotFoundError, KeyError, ValueError) as err:
        if "format_version" in str(err):
            raise
        group, ready = None, False
    if group is None or not ready:  # new, or killed while the arrays were being made: nothing computed yet
        return layout.create(store, spec, targets_of(spec.task, spec.positions, spec.orientations).numpy())
    stored = dict(group.attrs)["arguments"]
    given = spec.arguments()
    names = differing(stored, given)
    if not names:
        return group
    old_p = int(stored["n_positions"])
    if set(names) <= {"positions_sha256", "n_positions"} and _appends(group, spec, old_p):
        layout.grow(group, spec, targets_of(spec.task, spec.positions, spec.orientations).numpy(), old_p)
        return group
    detail = ", ".join(f"{n} (stored {_at(stored, n)!r}, given {_at(given, n)!r})" for n in names[:6])
    raise ManifoldError(f"store {store!r} was built with other arguments: {detail}; use another store, or the "
                        "same arguments to resume")


def _appends(group, spec: AtlasSpec, old_p: int) -> bool:
    old = np.asarray(group["positions"][:old_p])
    return spec.grid is None and old_p < spec.positions.shape[0] and np.array_equal(old, spec.positions[:old_p])


def _at(record: dict, dotted: str):
    value: Any = record
    for key in dotted.split("."):
        value = value.get(key) if isinstance(value, dict) else None
    if isinstance(value, str) and len(value) > 40:
        return value[:37] + "..."
    return value


class _Progress:
    """tqdm over poses (rate and time left) when asked and installed; else a line per chunk on stderr."""

    def __init__(self, total: int, show: bool) -> None:
        self.show, self.bar, self.total, self.count, self.t0 = show, None, total, 0, time.perf_counter()
        if show:
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, unit="pose", desc="atlas", smoothing=0.1)
            except ImportError:  # pragma: no cover - tqdm is in [viz] and [dev]
                self.bar = None

    def update(self, index: int, poses: int, seconds: float) -> None:
        self.count += poses
        if self.bar is not None:
            self.bar.update(poses)
        elif self.show:
            rate = self.count / max(time.perf_counter() - self.t0, 1e-9)
            left = (self.total - self.count) / max(rate, 1e-9)
            print(f"atlas: chunk {index} done, {self.count}/{self.total} poses, {rate:.1f} poses/s, "
                  f"{left:.0f} s left", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


__all__ = ["build_atlas", "DEFAULT_CHUNK"]
