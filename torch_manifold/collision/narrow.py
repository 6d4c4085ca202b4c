"""The narrow phase: exact distances decide the configurations the sphere cover cannot.

A sphere clearance is a lower bound of the exact one and at most the overshoots below it (:mod:`.spheres`;
the exact geometry is what the spheres cover: primitives and the meshes' convex hulls,
:class:`~torch_manifold.collision.exact.MeshGeometry` with ``convex=True``):

* self pair ``(a, b)``: ``d_exact - ov_a - ov_b <= d_spheres <= d_exact``;
* world pair ``(link l, obstacle)``: ``d_exact - ov_l <= d_spheres <= d_exact``.

So at margin ``m`` a pair is free when ``d_spheres > m`` (the spheres' own answer), in collision when
``d_spheres <= m - ov - BAND_SLACK`` (below its band), and otherwise **undecided**: its exact distance decides
(``> m`` free). A configuration is free when every pair is. Only the rows whose sphere clearance is at most ``m``
and above ``m - 2 max_overshoot - BAND_SLACK`` are looked at, and of those only the undecided pairs reach coal
(one configuration at a time). A :class:`PointCloud` has no exact geometry: a pair with one at most ``m`` stays
in collision. Only the hard decision changes; the clearance values (and their gradients) stay the spheres'.

The hulls are not the meshes: a concave link's hull may overlap another link where its mesh does not. So by
default (``meshes=True``) an element pair whose hull distance is at most ``m`` is asked again of the triangle
meshes (:mod:`.triangles`: coal's BVH test with the margin as its security margin, and a containment test),
and the row is free when every such pair is free by the meshes. The band above no longer bounds what the meshes
may free, so every row the spheres call colliding is looked at (pairs in the order of their sphere clearance,
stopping at the first contact); a row with a point cloud within the margin stays in collision. ``meshes=False``
decides by the hulls alone (faster where the hulls are tight, and then the band's bound holds).
"""
from __future__ import annotations

import logging
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ..errors import ManifoldWarning
from .errors import CollisionError
from .exact import MeshGeometry, exact_available
from .shapes import PointCloud

if TYPE_CHECKING:
    from .model import CollisionModel

Tensor = torch.Tensor
logger = logging.getLogger(__name__)

BAND_SLACK = 1e-3
"""Metres added below every pair's band: the overshoots are computed to about 1e-6 m (:mod:`.spheres`), so a pair
called colliding without an exact query is at least this much past what its overshoot allows."""

_PAIR_BLOCK = 1 << 21
"""Sphere-pair distances computed at once (rows times sphere pairs; bounds the memory of the self clearances)."""

_CLOUD_BLOCK = 1 << 21
"""Sphere-point distances of a point cloud computed at once (bounds the memory of its pair clearances)."""


class NarrowPhase:
    """The exact test of a :class:`CollisionModel`'s undecided rows (module docstring), its geometry built on first
    use. ``convex``: meshes as their hulls (the shapes the overshoot bounds refer to). ``meshes``: hull-colliding
    pairs asked again of the triangle meshes (module docstring; with ``convex`` only); False for the hulls alone.
    ``required``: a geometry that cannot be built raises; otherwise it warns once and the spheres decide alone
    (``failed`` says why). ``stats``: rows looked at, rows and pairs sent to coal, element pairs asked of the
    meshes, since it was made."""

    def __init__(self, convex: bool = True, required: bool = False, meshes: bool = True) -> None:
        self.convex = bool(convex)
        self.meshes = bool(meshes)
        self.required = bool(required)
        self.failed: str | None = None
        self._geometry: MeshGeometry | None = None
        self._sphere_pairs: tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.stats = {"rows_looked_at": 0, "rows_exact": 0, "pairs_exact": 0, "pairs_meshes": 0}

    @classmethod
    def configured(cls, setting: bool | None) -> NarrowPhase | None:
        """The narrow phase a model asked for: ``None`` (default) one where pinocchio and coal are installed,
        ``True`` one (raises when they are missing), ``False`` none."""
        if setting is None:
            return cls() if exact_available() else None
        if not isinstance(setting, bool):
            raise CollisionError(f"narrow_phase must be True, False or None (where installed), got {setting!r}")
        if setting and not exact_available():
            raise CollisionError("narrow_phase=True needs pinocchio with coal (pip install pin); "
                                 "narrow_phase=False keeps the spheres alone")
        return cls(required=True) if setting else None

    def __deepcopy__(self, memo: dict) -> NarrowPhase:
        return NarrowPhase(self.convex, self.required, self.meshes)  # pinocchio's objects stay: the copy builds its own

    def geometry(self, model: CollisionModel) -> MeshGeometry:
        """The exact geometry of ``model`` (built once), holding the model's current obstacles; raises
        :class:`CollisionError` when it cannot be built."""
        if self._geometry is None:
            try:
                self._geometry = MeshGeometry.from_model(model, convex=self.convex)
            except CollisionError as err:
                if self.required:
                    raise
                self.failed = str(err)
                warnings.warn(f"the exact narrow phase is off for this model, the spheres decide alone: {err} "
                              "(narrow_phase=False says so without this warning)", ManifoldWarning, stacklevel=3)
                raise
        g = self._geometry
        if len(g.obstacles) != len(model.obstacles) or any(a is not b for a, b in zip(g.obstacles, model.obstacles)):
            g.set_obstacles(model.obstacles)
        return g

    # ------------------------------------------------------------------ sphere clearances per pair
    def _pairs_of_spheres(self, model: CollisionModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sphere pairs ``i, j (Q,)`` of the model's self pairs, grouped by pair, their radius sums ``(Q,)`` and
        where each self pair's group starts ``(P,)`` (cached)."""
        key = (tuple(model.self_pairs), id(model.sphere_link), model.num_spheres)
        if self._sphere_pairs is None or self._sphere_pairs[0] != key:
            link = model.sphere_link.cpu().numpy()
            r = model.radii.detach().cpu().to(torch.float64).numpy()
            index = {name: k for k, name in enumerate(model.link_names)}
            si: list[np.ndarray] = []
            sj: list[np.ndarray] = []
            starts: list[int] = []
            count = 0
            for a, b in model.self_pairs:
                ia, ib = np.flatnonzero(link == index[a]), np.flatnonzero(link == index[b])
                starts.append(count)
                count += len(ia) * len(ib)
                si.append(np.repeat(ia, len(ib)))
                sj.append(np.tile(ib, len(ia)))
            i = np.concatenate(si) if si else np.zeros(0, dtype=np.int64)
            j = np.concatenate(sj) if sj else np.zeros(0, dtype=np.int64)
            self._sphere_pairs = (key, i, j, r[i] + r[j], np.array(starts, dtype=np.int64))
        return self._sphere_pairs[1:]

    def pair_clearances(self, model: CollisionModel, q: Tensor) -> tuple[Tensor, Tensor]:
        """Sphere clearances per pair at ``q: (B, n)``, CPU float64: ``self (B, P)`` over ``model.self_pairs`` and
        ``world (B, L, O)`` over (``model.link_names``, ``model.obstacles``)."""
        X = model.sphere_centres(q).detach().cpu().to(torch.float64)  # (B, S, 3)
        B, L = X.shape[0], len(model.link_names)
        self_d = np.full((B, len(model.self_pairs)), np.inf)
        if model.self_pairs:
            si, sj, rsum, starts = self._pairs_of_spheres(model)
            Xt = np.ascontiguousarray(X.numpy().transpose(2, 0, 1))  # (3, B, S)
            rows = max(1, _PAIR_BLOCK // len(si))
            for k in range(0, B, rows):
                d2 = sum(np.square(Xt[c, k:k + rows][:, si] - Xt[c, k:k + rows][:, sj]) for c in range(3))
                self_d[k:k + rows] = np.minimum.reduceat(np.sqrt(d2) - rsum, starts, axis=1)
        r = model.radii.detach().cpu().to(torch.float64)
        link = model.sphere_link.cpu()
        world = X.new_full((B, L, len(model.obstacles)), float("inf"))
        for o, ob in enumerate(model.obstacles):
            per_sphere = _cloud_sdf(ob, X) if isinstance(ob, PointCloud) else ob.sdf(X)  # (B, S)
            world[:, :, o].scatter_reduce_(1, link.expand(B, -1), per_sphere - r, "amin")
        return torch.from_numpy(self_d), world

    # ------------------------------------------------------------------ the decision
    def decide(self, model: CollisionModel, q: Tensor, clearance: Tensor, margin: float) -> Tensor:
        """``(B,)`` bool, free at ``margin``: the spheres' answer ``clearance > margin`` (``clearance: (B,)``, the
        model's hard min at ``q: (B, n)``), with the undecided rows decided by exact distances."""
        free = clearance > margin
        if self.failed is not None:
            return free
        meshes = self.meshes and self.convex
        floor = -float("inf") if meshes else margin - 2.0 * model.max_overshoot - BAND_SLACK
        rows = torch.nonzero(~free & (clearance > floor)).flatten()
        if rows.numel() == 0:
            return free
        self.stats["rows_looked_at"] += int(rows.numel())
        q_rows = q.detach()[rows].cpu().to(torch.float64)
        wanted, open_rows = self._undecided(model, q_rows, margin, meshes)
        if not open_rows:
            return free
        try:
            geometry = self.geometry(model)
        except CollisionError:
            if self.required:
                raise
            return free  # warned once: the spheres' answer
        answers, asked = geometry.free_rows(q_rows[open_rows], wanted, margin, meshes)
        self.stats["rows_exact"] += len(open_rows)
        self.stats["pairs_exact"] += sum(len(w) for w in wanted)
        self.stats["pairs_meshes"] += asked
        ok = torch.tensor(answers, dtype=torch.bool)
        decided = rows.cpu()[torch.tensor(open_rows)][ok]
        out = free.clone()
        out[decided.to(out.device)] = True
        return out

    def _undecided(self, model: CollisionModel, q: Tensor, margin: float, meshes: bool = False
                   ) -> tuple[list[list[tuple[str, str | int]]], list[int]]:
        """The rows of ``q: (R, n)`` no pair of which is surely colliding, and each one's pairs within the margin
        (``meshes``: only a point cloud within the margin is sure, and the pairs come deepest first)."""
        self_d, world = self.pair_clearances(model, q)
        ov = torch.tensor([model.overshoot[name] for name in model.link_names], dtype=torch.float64)
        index = {name: k for k, name in enumerate(model.link_names)}
        ia = torch.tensor([index[a] for a, _ in model.self_pairs], dtype=torch.long)
        ib = torch.tensor([index[b] for _, b in model.self_pairs], dtype=torch.long)
        hit_tol = margin + 1e-9  # the model's norms may round a few 1e-12 m differently from these
        self_hit = self_d <= hit_tol
        self_sure = self_d <= margin - (ov[ia] + ov[ib]) - BAND_SLACK
        cloud = torch.tensor([isinstance(ob, PointCloud) for ob in model.obstacles], dtype=torch.bool)
        world_hit = world <= hit_tol
        world_sure = (world <= margin - ov[None, :, None] - BAND_SLACK) | (world_hit & cloud)
        if meshes:  # the meshes may free what the hulls cannot: only a point cloud is sure
            self_sure, world_sure = torch.zeros_like(self_sure), world_hit & cloud
        sure = self_sure.any(1) | world_sure.flatten(1).any(1)
        wanted, open_rows = [], []
        for b in torch.nonzero(~sure).flatten().tolist():
            hits = torch.nonzero(self_hit[b]).flatten().tolist()
            pairs: list[tuple[str, str | int]] = [model.self_pairs[p] for p in hits]
            depth = [float(self_d[b, p]) for p in hits]
            for lk, o in torch.nonzero(world_hit[b]).tolist():
                pairs.append((model.link_names[lk], o))
                depth.append(float(world[b, lk, o]))
            wanted.append([pairs[k] for k in np.argsort(depth, kind="stable")] if meshes else pairs)
            open_rows.append(b)
        return wanted, open_rows

    def __repr__(self) -> str:
        built, failed = self._geometry is not None, self.failed is not None
        return f"NarrowPhase(convex={self.convex}, meshes={self.meshes}, built={built}, failed={failed})"


def _cloud_sdf(cloud: PointCloud, X: Tensor) -> Tensor:
    """``(B, S)`` signed distance of the sphere centres ``X: (B, S, 3)`` to a point cloud, a block at a time."""
    B, S, _ = X.shape
    block = max(1, _CLOUD_BLOCK // max(1, len(cloud.points)))
    flat = X.reshape(-1, 3)
    return torch.cat([cloud.sdf(flat[k:k + block]) for k in range(0, flat.shape[0], block)]).view(B, S)


__all__ = ["NarrowPhase", "BAND_SLACK"]
