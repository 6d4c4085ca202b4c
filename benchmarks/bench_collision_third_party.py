"""CollisionModel on third-party robots (example-robot-data) against the exact geometry: spheres alone and with
the narrow phase.

Per robot and self-collision source (the SRDF the package ships, and the automatic allowed-collision matrix,
``srdf="acm"``, as a user without an SRDF gets it), uniformly random configurations inside the joint limits,
self-collision only (no obstacles). Two exact references on every pair the model checks (``model.self_pairs``,
i.e. neither adjacent nor disabled by the SRDF / matrix): the collision elements with meshes as their convex hulls
(:class:`~torch_manifold.collision.exact.MeshGeometry`, coal; the shapes the spheres cover; held in
``tests/test_collision_exact.py`` against a reference without coal or pinocchio), and the triangle meshes
themselves (asked only where the hulls collide: a hull-free configuration is mesh-free): coal's BVH distance above 0
and neither solid holding the other by trimesh's ray parity (``untold``: rows freed with an open mesh in a pair,
whose inside trimesh cannot tell). The narrow phase's mesh test is held in ``tests/test_collision_meshes.py``
against trimesh. Counted for the spheres
alone (``narrow_phase=False``), the narrow phase on hulls alone (``NarrowPhase(meshes=False)``) and the default
narrow phase (hull-colliding pairs asked again of the meshes):

* ``unsafe``: called free where the reference is in collision (must be 0; the hulls for the first two, the meshes
  for the default);
* ``over-conservative``: among the configurations the reference calls free, the share called colliding
  (the issue's target: at most 5 % against the meshes).

Times: building the model (sphere fits, SRDF or matrix, its own health check), building the exact geometry,
and per configuration the sphere clearance, ``is_free`` with each narrow phase (least of three runs each), and
the full exact hull reference (single process, one torch thread).

Usage: ``python benchmarks/bench_collision_third_party.py [--quick] [--robots ur5 pr2 ...] [--count 200]``
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from torch_manifold.collision import CollisionModel
from torch_manifold.collision.exact import MeshGeometry
from torch_manifold.collision.narrow import NarrowPhase

ROBOTS = ("baxter", "tiago", "pr2", "talos", "xarm7", "ur5", "kinova")
QUICK_ROBOTS = ("xarm7",)


def _third_party():
    """``tests/_third_party.py``'s table of robots (URDF, base, end, shipped SRDF)."""
    tests = Path(__file__).resolve().parents[1] / "tests"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    import _third_party  # type: ignore[import-not-found]

    return _third_party.ROBOTS


def _configs(model: CollisionModel, count: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.chain.lower, model.chain.upper
    return lo + (hi - lo) * torch.rand(count, model.n, generator=g, dtype=torch.float64)


def _timed(fn, repeats: int = 1):
    """``fn()`` and the least wall time of ``repeats`` calls (the least: other work on a shared machine only adds)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _trimesh(shape) -> trimesh.Trimesh:
    """A collision element as a trimesh mesh in its link's frame (mesh files scaled; primitives tessellated)."""
    if shape.kind == "mesh":
        m = trimesh.load(str(shape.path), force="mesh")
        m.apply_scale(shape.scale)
    elif shape.kind == "box":
        m = trimesh.creation.box(extents=2 * np.asarray(shape.half))
    elif shape.kind == "cylinder":
        m = trimesh.creation.cylinder(radius=shape.radius, height=shape.length, sections=64)
    elif shape.kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=shape.radius)
    else:
        m = trimesh.creation.capsule(height=shape.length, radius=shape.radius)
    return m.apply_transform(shape.origin)


class _Solids:
    """Whether one link's solid holds the other's where their surfaces are apart, by trimesh (the narrow phase's own
    test is a winding number, :mod:`torch_manifold.collision.triangles`), posed by the model's kinematics: a
    watertight element holds another when it ``contains`` (ray parity) one of its vertices; an open element holds
    none of the other's bodies that has a vertex outside its convex hull, and cannot tell for one that has none."""

    def __init__(self, model: CollisionModel) -> None:
        self.model = model
        self.elements = {}
        for link, shapes in model.geometry.shapes.items():
            self.elements[link] = []
            for shape in shapes:
                m = _trimesh(shape)
                bodies = [np.asarray(b.vertices) for b in m.split(only_watertight=False)] or [np.asarray(m.vertices)]
                self.elements[link].append((m, bodies, None if m.is_watertight else m.convex_hull))

    def contained(self, q: torch.Tensor, pairs: list[tuple[str, str]]) -> tuple[bool, bool]:
        """``(held, untold)`` at one configuration ``q (n,)``: a solid holds a vertex of the other; an open element
        left it untold."""
        T = dict(zip(self.model.link_names, self.model.link_poses(q[None])[0].numpy()))
        untold = False
        for a, b in pairs:
            for outer_link, inner_link in ((a, b), (b, a)):
                M = np.linalg.solve(T[outer_link], T[inner_link])  # the inner link's frame in the outer's
                for outer, _, hull in self.elements[outer_link]:
                    for _, bodies, _ in self.elements[inner_link]:
                        for V in bodies:
                            P = V @ M[:3, :3].T + M[:3, 3]
                            if hull is None:
                                if bool(outer.contains(P[:1]).any()):
                                    return True, untold
                            elif bool(hull.contains(P).all()):
                                untold = True
        return False, untold


def _mesh_free(model: CollisionModel, q: torch.Tensor, hull: np.ndarray) -> tuple[np.ndarray, int]:
    """``(B,)`` free by the triangle meshes: hull-free rows are; elsewhere the hull-colliding pairs must be apart
    by coal's BVH distance and neither solid hold the other (:class:`_Solids`). Also the count of rows freed where
    an open mesh left containment untold."""
    meshes = MeshGeometry.from_model(model, convex=False)
    solids = _Solids(model)
    free = np.asarray((hull > 0).all(1))
    untold = 0
    for b in np.flatnonzero(~free):
        pairs = [model.self_pairs[p] for p in np.flatnonzero(hull[b] <= 0)]
        if bool((meshes.self_distances(q[b:b + 1], pairs) > 0).all()):
            held, unknown = solids.contained(q[b], pairs)
            free[b] = not held
            untold += int(unknown and not held)
    return free, untold


def _rates(free: np.ndarray, exact_free: np.ndarray) -> dict:
    return {"free": float(free.mean()), "unsafe": int((free & ~exact_free).sum()),
            "over_conservative": float((~free & exact_free).sum() / max(int(exact_free.sum()), 1))}


def measure(name: str, source: str, count: int, seed: int = 0) -> dict:
    """One row: robot ``name`` with self-collision ``source`` (``"srdf"``: the shipped one, ``"acm"``)."""
    r = _third_party()[name]
    srdf = r.srdf_path if source == "srdf" else "acm"
    model, build_s = _timed(lambda: CollisionModel.from_urdf(r.urdf_path, r.end, r.base, srdf=srdf))
    spheres = CollisionModel.from_urdf(r.urdf_path, r.end, r.base, srdf=srdf, narrow_phase=False)
    geometry, geometry_s = _timed(lambda: MeshGeometry.from_model(model))
    hulls_only = copy.deepcopy(model)
    hulls_only.narrow_phase = NarrowPhase(meshes=False)
    q = _configs(model, count, seed)
    for m in (model, hulls_only):
        m.narrow_phase.geometry(m)  # built once (timed above): not in is_free's time
        m.is_free(q[:2])  # first calls check the chain's array twin (and compile with numba): not timed
    with torch.no_grad():
        clearance, sphere_s = _timed(lambda: model(q), 3)
    narrow, narrow_s = _timed(lambda: model.is_free(q).numpy(), 3)
    by_hulls, hulls_s = _timed(lambda: hulls_only.is_free(q).numpy(), 3)
    model.narrow_phase.stats.update(rows_looked_at=0, rows_exact=0, pairs_exact=0, pairs_meshes=0)
    model.is_free(q)
    stats = dict(model.narrow_phase.stats)
    hull, exact_s = _timed(lambda: geometry.self_distances(q, model.self_pairs))
    exact_free = (hull > 0).all(1) if model.self_pairs else np.ones(count, bool)
    mesh_free, untold = _mesh_free(model, q, hull) if model.self_pairs else (exact_free, 0)
    alone = spheres.is_free(q).numpy()
    rows_exact = max(stats["rows_exact"], 1)
    return {
        "table": "third_party", "robot": name, "source": source, "configs": count, "links": len(model.link_names),
        "self_pairs": len(model.self_pairs), "spheres": model.num_spheres, "max_overshoot": model.max_overshoot,
        "exact_free": float(exact_free.mean()), "mesh_free": float(mesh_free.mean()), "mesh_untold": untold,
        **{f"spheres_{k}": v for k, v in _rates(alone, exact_free).items()},
        **{f"hulls_{k}": v for k, v in _rates(by_hulls, exact_free).items()},
        "hulls_over_conservative_meshes": float((~by_hulls & mesh_free).sum() / max(int(mesh_free.sum()), 1)),
        **{f"narrow_{k}": v for k, v in _rates(narrow, mesh_free).items()},
        "narrow_unsafe_hulls": int((narrow & ~exact_free).sum()),
        "build_s": build_s, "geometry_s": geometry_s, "sphere_ms": sphere_s / count * 1e3,
        "hulls_ms": hulls_s / count * 1e3, "narrow_ms": narrow_s / count * 1e3, "exact_ms": exact_s / count * 1e3,
        "rows_exact": stats["rows_exact"] / count, "pairs_exact": stats["pairs_exact"] / rows_exact,
        "pairs_meshes": stats["pairs_meshes"] / rows_exact, "spheres_min_clearance": float(clearance.min()),
    }


def run(quick: bool = False, robots: list[str] | None = None, count: int | None = None) -> list[dict]:
    """Rows of the table: every robot of ``robots`` (default :data:`ROBOTS`; quick: :data:`QUICK_ROBOTS`) with its
    shipped SRDF and with the automatic matrix, ``count`` configurations each (default 200; quick: 16)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    rows = []
    try:
        for name in robots or (QUICK_ROBOTS if quick else ROBOTS):
            sources = (["srdf"] if _third_party()[name].srdf else []) + ["acm"]
            for source in sources:
                rows.append(measure(name, source, count or (16 if quick else 200)))
                print(rows[-1], flush=True)
    finally:
        torch.set_num_threads(threads)
    return rows


def table(rows: list[dict]) -> str:
    """The markdown table of :func:`run` rows."""
    lines = [
        "| robot | self pairs from | links / checked pairs / spheres | max overshoot (m) | exact free: hulls /"
        " meshes (untold) | spheres: free / unsafe / over-conservative (vs hulls) | narrow phase, hulls only: free /"
        " unsafe / over-conservative vs hulls (vs meshes) | narrow phase, meshes (default): free / unsafe /"
        " over-conservative (vs meshes) | build model / exact geometry (s) | ms per config: spheres / is_free hulls"
        " only / is_free meshes / exact hull reference | rows to coal per config; pairs, mesh pairs per row |",
        "|---|---|---|---:|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        source = "shipped SRDF" if r["source"] == "srdf" else "automatic matrix (no SRDF)"
        lines.append(
            f"| {r['robot']} | {source} | {r['links']} / {r['self_pairs']} / {r['spheres']} | "
            f"{r['max_overshoot']:.3f} | {r['exact_free']:.3f} / {r['mesh_free']:.3f} ({r['mesh_untold']}) | "
            f"{r['spheres_free']:.3f} / {r['spheres_unsafe']} / {r['spheres_over_conservative']:.3f} | "
            f"{r['hulls_free']:.3f} / {r['hulls_unsafe']} / {r['hulls_over_conservative']:.3f} "
            f"({r['hulls_over_conservative_meshes']:.3f}) | "
            f"{r['narrow_free']:.3f} / {r['narrow_unsafe']} / {r['narrow_over_conservative']:.3f} | "
            f"{r['build_s']:.1f} / {r['geometry_s']:.2f} | "
            f"{r['sphere_ms']:.3f} / {r['hulls_ms']:.2f} / {r['narrow_ms']:.2f} / {r['exact_ms']:.2f} | "
            f"{r['rows_exact']:.2f}; {r['pairs_exact']:.1f}, {r['pairs_meshes']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one small robot, 16 configurations")
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, help="a subset of the robots")
    parser.add_argument("--count", type=int, help="configurations per row (default 200; quick: 16)")
    args = parser.parse_args(argv)
    print(f"CollisionModel on third-party robots vs exact hulls and meshes, CPU, torch {torch.__version__}")
    print(table(run(quick=args.quick, robots=args.robots, count=args.count)))


if __name__ == "__main__":
    main()
