"""The automatic allowed-collision matrix: which link pairs a self-collision check should skip, MoveIt-style.

What MoveIt's setup assistant does, for a model built with every checkable pair (see :mod:`.robot`):

* ``Adjacent``: links of one rigid body or joined by one chain joint (never checked anyway);
* ``Default``: pairs in collision in the default state (each chain joint at 0 clipped into its limits, the
  held joints as the model holds them) and on at least ``default_share`` (0.5) of the samples (MoveIt takes
  them all; one free on most samples is a real collision of that state and stays checked, named in ``notes``);
* ``Always``: pairs in collision on at least ``always`` (0.95) of ``samples`` (1000) uniform random
  configurations within the joint limits (seeded);
* ``Never`` (only with ``never=True``; unsafe: a pair that never met in the sample may meet elsewhere): pairs
  in collision on none of them.

"In collision" is decided by EXACT geometry, the model's :class:`~.exact.MeshGeometry` (coal through
pinocchio's URDF geometry) as the default narrow phase :mod:`.narrow` decides: a pair collides when its convex
hulls' signed distance is at most ``contact`` (m, default 0: touching or penetrating) and its triangle meshes
are not free at that margin either (:mod:`.triangles`: surfaces apart and neither solid inside the other), so a
concave pair whose hulls always overlap but whose meshes part stays checked. ``meshes=False``: the hulls
alone; ``convex=False``: coal's triangle-mesh distance alone (as MoveIt). The conservative sphere cover prunes:
a pair the spheres call free is exactly free, so only the (configuration, pair) cells the spheres put in
contact are checked, and a pair whose spheres are free on more than ``1 - always`` of the samples is never
checked at all. Without pinocchio and coal (``pip install pin``) the spheres decide alone (``method="spheres"``,
warned: they see pairs within the cover's overshoot as colliding).

The result (:class:`AllowedCollisionMatrix`) says which pairs and why (``reasons``, ``counts()``,
``report()``), with each examined pair's collision share; ``to_srdf()`` writes it as MoveIt's
``<disable_collisions link1 link2 reason=.../>``. It is cached on disk once per robot (:func:`cache_dir`): the
key is the URDF text, the chain, its limits, the held joints, the links and pairs examined and the settings.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ManifoldWarning
from .cache import CACHE_ENV, atomic_write, cache_root, file_hash
from .errors import CollisionError
from .srdf import pair_key, write_srdf

logger = logging.getLogger(__name__)

Pair = tuple[str, str]
_VERSION = 2  # bump when the decisions change, so old cache files are not read (2: meshes where the hulls collide)


@dataclass(frozen=True)
class AcmSettings:
    """How the automatic matrix is decided (module docstring): ``samples`` random configurations, the share
    ``always`` that makes a pair ``Always``, ``default_share`` the share a pair in collision in the default state
    must also collide on to be ``Default`` (MoveIt takes every one; one that is free on most samples is a real
    collision of the default state, kept and named in the notes), ``never`` (also disable pairs never in
    collision: unsafe, off), ``contact`` (m) the distance at or below which a pair is in collision, ``convex``
    (the exact geometry takes meshes as their convex hulls, as the narrow phase does; False: the triangle meshes),
    ``meshes`` (with ``convex``: a pair whose hulls collide is decided by its triangle meshes; False: the hulls),
    ``seed`` of the samples, ``cache`` (read and write the disk cache)."""

    samples: int = 1000
    always: float = 0.95
    default_share: float = 0.5
    never: bool = False
    contact: float = 0.0
    convex: bool = True
    meshes: bool = True
    seed: int = 0
    cache: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.samples, int) or self.samples < 1:
            raise CollisionError(f"AcmSettings.samples must be an int >= 1, got {self.samples!r}")
        if not (isinstance(self.always, (int, float)) and 0.0 < self.always <= 1.0):
            raise CollisionError(f"AcmSettings.always must be a share in (0, 1], got {self.always!r}")
        if not (isinstance(self.default_share, (int, float)) and 0.0 <= self.default_share <= 1.0):
            raise CollisionError(f"AcmSettings.default_share must be a share in [0, 1], got {self.default_share!r}")
        if not (isinstance(self.contact, (int, float)) and 0.0 <= self.contact < float("inf")):
            raise CollisionError(f"AcmSettings.contact must be a finite distance >= 0 (m), got {self.contact!r}")

    def decisive(self) -> dict[str, Any]:
        """The settings that change the result (the cache key's part)."""
        return {k: v for k, v in asdict(self).items() if k != "cache"}


@dataclass
class AllowedCollisionMatrix:
    """Link pairs a self-collision check skips, and why (module docstring).

    ``reasons``: ``{(a, b): reason}`` (sorted names; reason one of ``Adjacent, Default, Always, Never``);
    ``shares``: ``{(a, b): share}`` the exact collision share over the samples of each pair examined exactly
    (the others were free by the spheres on more than ``1 - always`` of them); ``method``: ``"coal hulls then
    meshes"`` (the default), ``"coal hulls"``, ``"coal meshes"`` or ``"spheres"``; ``seconds``: time to compute
    (the original computation when ``cached``).
    """

    robot: str
    reasons: dict[Pair, str]
    shares: dict[Pair, float]
    settings: AcmSettings
    method: str
    pairs_checked: int
    seconds: float = 0.0
    cached: bool = False
    key: str = ""
    notes: list[str] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        """``{reason: number of pairs}`` for every reason (zeros included)."""
        out = {r: 0 for r in ("Adjacent", "Default", "Always", "Never")}
        for reason in self.reasons.values():
            out[reason] = out.get(reason, 0) + 1
        return out

    def pairs(self, reason: str | None = None) -> list[Pair]:
        """The disabled pairs (of one ``reason``, or all), sorted."""
        return sorted(p for p, r in self.reasons.items() if reason is None or r == reason)

    def disabled(self) -> list[tuple[str, str, str]]:
        """``[(link1, link2, reason), ...]`` as :func:`~torch_manifold.collision.disabled_pairs` returns them."""
        return [(a, b, self.reasons[(a, b)]) for a, b in self.pairs()]

    def to_srdf(self) -> str:
        """The matrix as SRDF text (``<disable_collisions .../>`` per pair; MoveIt and ``disabled_pairs`` read it)."""
        return write_srdf(self.robot, self.disabled())

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_srdf` to ``path``; returns the path."""
        path = Path(path)
        path.write_text(self.to_srdf())
        return path

    def report(self) -> str:
        """A few lines: counts per reason, how it was decided, and each non-adjacent pair with its share."""
        counts = ", ".join(f"{v} {k}" for k, v in self.counts().items())
        head = (f"allowed-collision matrix of {self.robot!r}: {counts} ({self.pairs_checked} pairs examined, "
                f"{self.settings.samples} samples, by {self.method}, {self.seconds:.1f} s"
                f"{', from the cache' if self.cached else ''})")
        lines = [head]
        for pair in self.pairs():
            if self.reasons[pair] != "Adjacent":
                share = self.shares.get(pair)
                tail = "" if share is None else f" (in collision on {share:.0%} of the samples)"
                lines.append(f"  {self.reasons[pair]:<8} {pair[0]} - {pair[1]}{tail}")
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])

    def to_json(self) -> dict[str, Any]:
        return {"version": _VERSION, "robot": self.robot, "method": self.method, "seconds": self.seconds,
                "pairs_checked": self.pairs_checked, "settings": asdict(self.settings), "notes": self.notes,
                "reasons": [[a, b, r] for (a, b), r in self.reasons.items()],
                "shares": [[a, b, s] for (a, b), s in self.shares.items()]}

    @classmethod
    def from_json(cls, data: dict[str, Any], settings: AcmSettings, key: str) -> AllowedCollisionMatrix:
        return cls(data["robot"], {(a, b): r for a, b, r in data["reasons"]},
                   {(a, b): float(s) for a, b, s in data["shares"]}, settings, data["method"],
                   int(data["pairs_checked"]), float(data["seconds"]), True, key, list(data["notes"]))


# ------------------------------------------------------------------------------------------- the spheres
def sphere_pair_distances(model, q: torch.Tensor, pairs: list[Pair], chunk: int = 256) -> np.ndarray:
    """``(B, P)`` smallest sphere-sphere signed distance of each link pair of ``model`` at ``q: (B, n)`` (a lower
    bound of the links' true distance: the spheres contain the geometry)."""
    index = {name: i for i, name in enumerate(model.link_names)}
    link = model.sphere_link.cpu().numpy()
    si: list[np.ndarray] = []
    sj: list[np.ndarray] = []
    starts: list[int] = []
    for a, b in pairs:
        ia, ib = np.nonzero(link == index[a])[0], np.nonzero(link == index[b])[0]
        starts.append(sum(len(x) for x in si))
        si.append(np.repeat(ia, len(ib)))
        sj.append(np.tile(ib, len(ia)))
    out = np.full((q.shape[0], len(pairs)), np.inf)
    if not pairs:
        return out
    i, j = np.concatenate(si), np.concatenate(sj)
    r = model.radii.detach().cpu().double().numpy()
    rsum = r[i] + r[j]
    for start in range(0, q.shape[0], chunk):
        with torch.no_grad():
            X = model.sphere_centres(q[start:start + chunk]).detach().cpu().double().numpy()  # (b, S, 3)
        d2 = sum((X[:, i, c] - X[:, j, c]) ** 2 for c in range(3))  # (b, sphere pairs)
        out[start:start + chunk] = np.minimum.reduceat(np.sqrt(d2) - rsum, starts, axis=1)
    return out


# ------------------------------------------------------------------------------------------- the decision
def default_state(model) -> torch.Tensor:
    """``(1, n)``: every chain joint at 0 clipped into its limits (MoveIt's default state)."""
    lo, hi = model.chain.lower.detach().cpu().double(), model.chain.upper.detach().cpu().double()
    return torch.zeros(1, model.n, dtype=torch.float64).clamp(lo, hi)


def random_states(model, count: int, seed: int) -> torch.Tensor:
    """``(count, n)`` uniform random configurations within the chain's limits (seeded)."""
    lo, hi = model.chain.lower.detach().cpu().double(), model.chain.upper.detach().cpu().double()
    bad = [name for name, a, b in zip(model.chain.joint_names, lo.tolist(), hi.tolist())
           if not (np.isfinite(a) and np.isfinite(b))]
    if bad:
        raise CollisionError(f"the automatic allowed-collision matrix samples within the joint limits, but joints "
                             f"{bad} have none: give an SRDF (srdf=) or srdf=None to check every pair")
    u = torch.from_numpy(np.random.default_rng(seed).random((count, model.n)))
    return lo + u * (hi - lo)


def _exact(model, settings: AcmSettings, notes: list[str]) -> Any:
    """The model's :class:`~.exact.MeshGeometry`, or None (warned) without pinocchio and coal."""
    from .exact import INSTALL, MeshGeometry, exact_available

    if exact_available():
        return MeshGeometry.from_model(model, convex=settings.convex)
    msg = (f"{INSTALL}: the automatic allowed-collision matrix is decided by the sphere cover alone, which sees "
           "links within its overshoot as colliding and so may disable pairs that only come close")
    warnings.warn(msg, ManifoldWarning, stacklevel=4)
    notes.append(msg)
    return None


class _Table:
    """Which (configuration, pair) cells are in collision: free where the spheres are apart by more than
    ``contact``, else decided by the exact geometry (``None``: the spheres decide; ``meshes``: by its
    :meth:`~.exact.MeshGeometry.free_rows`, the hulls then the meshes). Row 0 is the default state."""

    def __init__(self, model, q: torch.Tensor, pairs: list[Pair], contact: float, exact: Any,
                 meshes: bool = False) -> None:
        self.hit = sphere_pair_distances(model, q, pairs) <= contact  # (R, P)
        self.q, self.pairs, self.contact, self.exact, self.meshes = q, pairs, contact, exact, meshes

    def cells(self, row: int, ps: np.ndarray) -> np.ndarray:
        """``(len(ps),)`` bool: pairs ``ps`` in collision at row ``row``."""
        out = self.hit[row, ps].copy()
        if self.exact is not None and out.any():
            wanted = [self.pairs[p] for p in ps[out]]
            q = self.q[row:row + 1]
            if self.meshes:  # one pair per row of the same configuration: each pair's own answer
                free, _ = self.exact.free_rows(q.expand(len(wanted), -1), [[p] for p in wanted], self.contact)
                out[out] = ~np.asarray(free, dtype=bool)
            else:
                out[out] = self.exact.pair_distances(q, [wanted])[0] <= self.contact
        return out

    def counts(self, need: np.ndarray, never: bool) -> tuple[np.ndarray, np.ndarray]:
        """``(hits (P,), complete (P,))`` over rows 1.. : each pair's collisions, counted while it may still reach
        ``need`` of them (or, with ``never``, until its first); ``complete`` where every row was counted."""
        hit = self.hit[1:]
        hits = np.zeros(hit.shape[1], dtype=np.int64)
        left = hit.sum(0)  # sphere contacts not yet examined: an upper bound of the collisions to come
        active = (left >= need) | (never & (left > 0))
        for row in range(hit.shape[0]):
            ps = np.nonzero(active & hit[row])[0]
            if not len(ps):
                continue
            hits[ps] += self.cells(row + 1, ps)
            left[ps] -= 1
            active &= (hits + left >= need) | (never & (hits == 0))
        return hits, left == 0


def _decide(table: _Table, settings: AcmSettings, notes: list[str]) -> tuple[dict[Pair, str], dict[Pair, float]]:
    """``({pair: reason}, {pair: exact collision share})`` of the table's pairs (module docstring)."""
    n = table.hit.shape[0] - 1
    every = np.arange(len(table.pairs))
    in_default = table.cells(0, every)
    always = int(np.ceil(settings.always * n))
    need = np.where(in_default, int(np.ceil(min(settings.always, settings.default_share) * n)), always)
    hits, complete = table.counts(need, settings.never)
    reasons: dict[Pair, str] = {}
    shares = {table.pairs[p]: hits[p] / n for p in every if complete[p] and table.hit[1:, p].any()}
    for p, pair in enumerate(table.pairs):
        if hits[p] >= always:
            reasons[pair] = "Always"
        elif in_default[p] and hits[p] >= need[p]:
            reasons[pair] = "Default"
        elif in_default[p]:
            notes.append(f"{pair[0]} - {pair[1]} collide in the default state but on under "
                         f"{settings.default_share:.0%} of the samples: kept (a real collision of the default state)")
        elif settings.never and complete[p] and hits[p] == 0:
            reasons[pair] = "Never"
    return reasons, shares


def compute_matrix(model, settings: AcmSettings | None = None) -> AllowedCollisionMatrix:
    """The automatic matrix of ``model`` (a :class:`~.model.CollisionModel` built with the pairs to examine
    as its ``self_pairs``), uncached (module docstring)."""
    settings = settings or AcmSettings()
    t0 = time.perf_counter()
    notes: list[str] = []
    pairs = [pair_key(a, b) for a, b in model.self_pairs]
    q = torch.cat([default_state(model), random_states(model, settings.samples, settings.seed)])
    exact = _exact(model, settings, notes) if pairs else None
    meshes = settings.meshes and settings.convex
    found, shares = _decide(_Table(model, q, pairs, settings.contact, exact, meshes), settings, notes)
    reasons: dict[Pair, str] = {pair_key(a, b): "Adjacent" for (a, b), why in model.excluded_pairs.items()
                                if why in ("same body", "adjacent")}
    reasons.update(found)
    return AllowedCollisionMatrix(_robot_name(model), reasons, shares, settings, _method(exact is not None, settings),
                                  len(pairs), time.perf_counter() - t0, notes=notes)


def _method(exact: bool, settings: AcmSettings) -> str:
    if not exact:
        return "spheres"
    return ("coal hulls then meshes" if settings.meshes else "coal hulls") if settings.convex else "coal meshes"


def _robot_name(model) -> str:
    from ..kinematics.urdf_source import read_urdf_text
    from .srdf import robot_name

    return robot_name(read_urdf_text(model.urdf_source)) or "robot"


# ------------------------------------------------------------------------------------------- the cache
def cache_dir() -> Path:
    """Where computed matrices are kept: the ``acm/`` folder of :func:`~.cache.cache_root`
    (``$TORCH_MANIFOLD_CACHE``, else ``$XDG_CACHE_HOME/torch_manifold``, else ``~/.cache/torch_manifold``)."""
    return cache_root() / "acm"


def cache_key(model, settings: AcmSettings, method: str) -> str:
    """SHA-256 over what decides the matrix: the URDF text, the chain and its limits, the held joints, the links,
    their mesh files (names and contents), the pairs examined, the settings, the method (hulls, hulls then meshes,
    meshes, spheres) and the code that decides (this module, :mod:`.exact` and :mod:`.triangles`)."""
    from ..kinematics.urdf_source import read_urdf_text

    meshes = sorted({(str(s.path), file_hash(s.path) if s.path.is_file() else "")
                     for shapes in model.geometry.shapes.values() for s in shapes if s.path is not None})
    code = "".join(Path(__file__).with_name(f).read_text() for f in ("acm.py", "exact.py", "triangles.py"))
    parts = {
        "version": _VERSION, "method": method, "settings": settings.decisive(),
        "code": hashlib.sha256(code.encode()).hexdigest(),  # the decisions change with the exact geometry's code
        "urdf": hashlib.sha256(read_urdf_text(model.urdf_source).encode()).hexdigest(),
        "chain": [model.chain.base_link, model.chain.end_link, list(model.chain.joint_names)],
        "limits": [[round(float(v), 12) for v in t.tolist()] for t in (model.chain.lower, model.chain.upper)],
        "held": sorted((k, round(float(v), 12)) for k, v in model.held_joints.items()),
        "links": list(model.link_names), "pairs": [list(p) for p in model.self_pairs], "meshes": meshes,
        "overshoot": model.max_overshoot if method == "spheres" else None,
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def _load(path: Path, settings: AcmSettings, key: str) -> AllowedCollisionMatrix | None:
    try:
        data = json.loads(path.read_text())
        if data.get("version") != _VERSION:
            return None
        return AllowedCollisionMatrix.from_json(data, settings, key)
    except (OSError, ValueError, KeyError, TypeError) as err:
        logger.warning("unreadable allowed-collision cache file %s (%s): computing again", path, err)
        return None


def _store(path: Path, acm: AllowedCollisionMatrix) -> None:
    atomic_write(path, json.dumps(acm.to_json()).encode(), "allowed-collision")


def automatic_matrix(model, settings: AcmSettings | None = None) -> AllowedCollisionMatrix:
    """:func:`compute_matrix`, read from the disk cache when an earlier build computed it (``settings.cache``)."""
    settings = settings or AcmSettings()
    from .exact import exact_available

    method = _method(exact_available(), settings)
    key = cache_key(model, settings, method)
    path = cache_dir() / f"{key[:32]}.json"
    if settings.cache and path.is_file():
        cached = _load(path, settings, key)
        if cached is not None:
            logger.info("allowed-collision matrix of %r read from %s", cached.robot, path)
            return cached
    acm = compute_matrix(model, settings)
    acm.key = key
    if settings.cache:
        _store(path, acm)
    logger.info("%s", acm.report())
    return acm


__all__ = ["AcmSettings", "AllowedCollisionMatrix", "CACHE_ENV", "automatic_matrix", "cache_dir",
           "cache_key", "compute_matrix", "default_state", "random_states",
           "sphere_pair_distances"]
