"""The :class:`Atlas`: a built store read back, and its queries.

``Atlas.open(store)`` (or :func:`open_atlas`) reads the store's small arrays into memory (positions, orientations,
``reachable``, ``q``, the voxel measures, the criteria; ``spread`` on first use) as numpy arrays; the queries:

* :meth:`Atlas.reachability` ``-> (P,)`` the reachability index per voxel (share of orientations reached);
* :meth:`Atlas.best` ``(criterion) -> (value (P, O), q (P, O, n))``;
* :meth:`Atlas.nearest` ``(positions (B, D)) -> (B,)`` the nearest voxel (grid arithmetic, else a k-d tree);
* :meth:`Atlas.lookup` ``(position, orientation=None) -> PoseRecord`` the nearest stored pose's record;
* :meth:`Atlas.reachable_at` ``(positions (B, D)) -> (B,)`` bool: the nearest voxel reaches some orientation;
* :meth:`Atlas.seeds` ``(position, orientation=None) -> (k, n)`` warm starts (the proof and the spread samples).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ManifoldError
from . import layout
from .grid import Grid


@dataclass
class PoseRecord:
    """What the atlas holds at one pose (``p``: voxel, ``o``: orientation index).

    Attributes:
        position: ``(D,)``; orientation: ``(3, 3)``; reachable: bool; q: ``(n,)`` the proof (NaN if not reached);
        residual: its task residual; n_components: int; component_length: ``(n_components,)`` rad;
        criteria: ``name -> (value, q (n,))``; spread: ``(k, n)`` warm starts.
    """

    p: int
    o: int
    position: np.ndarray
    orientation: np.ndarray
    reachable: bool
    q: np.ndarray
    residual: float
    n_components: int
    component_length: np.ndarray
    criteria: dict[str, tuple[float, np.ndarray]] = field(default_factory=dict)
    spread: np.ndarray | None = None


class Atlas:
    """A workspace atlas read from its store (see the module docstring for the queries)."""

    def __init__(self, group, store) -> None:
        if not layout.is_ready(group):
            raise ManifoldError(f"store {store!r} is not a finished atlas store (no 'ready' atlas attributes)")
        self.store = store
        self.group = group
        attrs = dict(group.attrs)
        self.arguments: dict = attrs["arguments"]
        self.criteria: list[str] = list(attrs.get("criteria", []))
        self.joint_names = attrs.get("joint_names")
        self.positions = np.asarray(group["positions"][:])
        self.orientations = np.asarray(group["orientations"][:])
        self.targets = np.asarray(group["targets"][:])
        self._flat_orientations = np.ascontiguousarray(self.orientations.reshape(-1, 9))
        self.done = layout.done_chunks(group)
        self.reachable = np.asarray(group["reachable"][:])
        self.q = np.asarray(group["q"][:])
        self.residual = np.asarray(group["residual"][:])
        self.n_components = np.asarray(group["n_components"][:])
        self.component_length = np.asarray(group["component_length"][:])
        self.voxel = {name.split("/", 1)[1]: np.asarray(group[name][:]) for name in layout.VOXEL_ARRAYS}
        self._criteria = {c: (np.asarray(group[f"criteria/{c}/value"][:]), np.asarray(group[f"criteria/{c}/q"][:]))
                          for c in self.criteria}
        self._spread: tuple[np.ndarray, np.ndarray] | None = None
        grid = self.arguments.get("grid")
        self.grid = None if grid is None else Grid(tuple(grid["lower"]), tuple(grid["upper"]), grid["resolution"])
        self._tree: Any = None
        if self.grid is not None:
            self._lower, self._shape, self._res = self.grid.lower, self.grid.shape, self.grid.resolution
            self._strides = tuple(int(np.prod(self._shape[i + 1:])) for i in range(len(self._shape)))
        self.build_report: dict = {}

    @classmethod
    def open(cls, store) -> Atlas:
        """The atlas in ``store`` (a path, fsspec URL or zarr store)."""
        return cls(layout.open_group(store, mode="r"), store)

    # ------------------------------------------------------------------ sizes and state
    @property
    def shape(self) -> tuple[int, int]:
        """``(P, O)``: positions and orientations."""
        return int(self.positions.shape[0]), int(self.orientations.shape[0])

    @property
    def complete(self) -> bool:
        """Whether every chunk is done."""
        return bool(self.done.all())

    def missing_chunks(self) -> list[int]:
        """Indices of the chunks not done (a resumed build computes these)."""
        return [int(k) for k in np.flatnonzero(~self.done)]

    def info(self) -> str:
        """A few lines: task, sizes, completeness, reachability, criteria."""
        P, O = self.shape
        a = self.arguments
        ri = self.reachability()
        lines = [f"atlas {self.store}", f"  task: {a['task']['repr'][:100]}",
                 f"  positions: {P}" + (f" (grid {a['grid']})" if a.get("grid") else ""),
                 f"  orientations: {O}; poses: {P * O}; chunks: {int(self.done.sum())}/{self.done.size} done",
                 f"  reachable poses: {int(self.reachable.sum())} ({self.reachable.mean():.1%}); voxels with a "
                 f"reached orientation: {int((np.nan_to_num(ri) > 0).sum())}; mean reachability index "
                 f"{np.nanmean(ri) if np.isfinite(ri).any() else float('nan'):.3f}",
                 f"  criteria: {', '.join(self.criteria) or '(none)'}; seed {a['seed']}; settings {a['settings']}"]
        return "\n".join(lines)

    # ------------------------------------------------------------------ queries
    def reachability(self) -> np.ndarray:
        """``(P,)`` reachability index (share of the orientations reached, 0..1; NaN where not computed)."""
        return self.voxel["reachability"]

    def best(self, criterion: str) -> tuple[np.ndarray, np.ndarray]:
        """``(value (P, O), q (P, O, n))`` of a criterion's best configuration per pose (NaN where none)."""
        if criterion not in self._criteria:
            raise ManifoldError(f"criterion {criterion!r} is not in this atlas; it has {self.criteria}")
        return self._criteria[criterion]

    def capability(self, criterion: str, reduce: str = "mean") -> np.ndarray:
        """``(P,)`` a criterion's ``"mean"`` or ``"max"`` over the reached orientations of each voxel."""
        if reduce not in ("mean", "max"):
            raise ManifoldError(f"reduce must be 'mean' or 'max', got {reduce!r}")
        self.best(criterion)
        return np.asarray(self.group[f"criteria/{criterion}/voxel_{reduce}"][:])

    def nearest(self, positions) -> np.ndarray:
        """``(B,)`` the nearest voxel of each row of ``positions (B, D)`` (or one ``(D,)``)."""
        pts = np.asarray(positions, dtype=np.float64)
        pts = pts[None] if pts.ndim == 1 else pts
        if pts.ndim != 2 or pts.shape[1] != self.positions.shape[1]:
            raise ManifoldError(f"positions must have shape (B, {self.positions.shape[1]}), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ManifoldError("positions has non-finite (NaN or inf) entries")
        if self.grid is not None:
            return self.grid.index_of(pts)
        if self._tree is None:
            try:
                from scipy.spatial import cKDTree
                self._tree = cKDTree(self.positions)
            except ImportError:  # pragma: no cover - scipy is in [collision] and [dev]
                self._tree = False
        if self._tree is False:
            d = ((pts[:, None, :] - self.positions[None]) ** 2).sum(-1)
            return np.argmin(d, axis=1)
        return np.asarray(self._tree.query(pts)[1], dtype=np.int64)

    def nearest_orientation(self, orientation) -> int:
        """The stored orientation closest (largest ``trace(R_o^T R)``) to ``orientation (3, 3)``."""
        if orientation is None or self.orientations.shape[0] == 1:
            return 0
        R = np.asarray(orientation, dtype=np.float64)
        if R.shape != (3, 3):
            raise ManifoldError(f"orientation must be a (3, 3) matrix, got shape {R.shape}")
        score = self._flat_orientations @ R.reshape(9)  # trace(R_o^T R) for every o
        if score[0] != score[0]:
            raise ManifoldError("orientation has non-finite entries")
        return int(score.argmax())

    def _nearest_one(self, position) -> int:
        """The nearest voxel of one ``(D,)`` position; on a grid by plain float arithmetic (no array set-up)."""
        if self.grid is None or len(position) != len(self._lower):
            return int(self.nearest(position)[0])
        index = 0
        for x, lo, k, stride in zip(position, self._lower, self._shape, self._strides):
            i = round((float(x) - lo) / self._res)
            if i != i:  # NaN
                raise ManifoldError(f"position has non-finite entries: {list(position)}")
            index += min(max(i, 0), k - 1) * stride
        return index

    def lookup(self, position, orientation=None) -> PoseRecord:
        """The record of the stored pose nearest to ``(position (D,), orientation (3, 3) or None)``."""
        p, o = self._nearest_one(position), self.nearest_orientation(orientation)
        k = int(self.n_components[p, o])
        spread_q, spread_n = self._spreads()
        return PoseRecord(p, o, self.positions[p], self.orientations[o], bool(self.reachable[p, o]), self.q[p, o],
                          float(self.residual[p, o]), k, self.component_length[p, o, :k],
                          {c: (float(v[p, o]), q[p, o]) for c, (v, q) in self._criteria.items()},
                          spread_q[p, o, :int(spread_n[p, o])])

    def reachable_at(self, positions) -> np.ndarray:
        """``(B,)`` bool: the nearest voxel of each position reaches at least one orientation."""
        return np.nan_to_num(self.reachability()[self.nearest(positions)]) > 0

    def seeds(self, position, orientation=None) -> np.ndarray:
        """``(k, n)`` warm starts for a pose near the stored ones: the nearest pose's spread samples (the proof
        first); empty when it was not reached."""
        return self.lookup(position, orientation).spread  # type: ignore[return-value]

    def _spreads(self) -> tuple[np.ndarray, np.ndarray]:
        if self._spread is None:
            self._spread = (np.asarray(self.group["spread"][:]), np.asarray(self.group["n_spread"][:]))
        return self._spread

    def __repr__(self) -> str:
        P, O = self.shape
        return (f"Atlas(positions={P}, orientations={O}, reachable={int(self.reachable.sum())}/{P * O}, "
                f"chunks={int(self.done.sum())}/{self.done.size}, criteria={self.criteria})")


def open_atlas(store) -> Atlas:
    """:meth:`Atlas.open`."""
    return Atlas.open(store)


__all__ = ["Atlas", "PoseRecord", "open_atlas"]
