"""The narrow phase decides by the triangle meshes where their hulls overlap (collision/triangles.py,
``MeshGeometry.free_rows``, ``NarrowPhase(meshes=True)``, the default).

Reference, independent of coal and pinocchio: the URDF's collision mesh files loaded by trimesh, scaled and posed
by the model's own kinematics (``CollisionModel.link_poses``, torch). Two triangle meshes touch when an edge of one
crosses a triangle of the other (trimesh ray tests, rtree); otherwise their distance is the least of the
vertex-to-surface distances both ways (``trimesh.proximity.closest_point``) and the edge-to-edge ones (segment
distances here), and one solid holds the other when a vertex of it is inside the other by trimesh's ray-parity
``contains``.
"""
import copy
import textwrap

import numpy as np
import pytest
import torch
import trimesh
from _third_party import robot

from torch_manifold.collision import Box, CollisionModel, Sphere
from torch_manifold.collision.exact import exact_available
from torch_manifold.collision.narrow import NarrowPhase
from torch_manifold.collision.triangles import MeshDecider, TriangleMesh, winding_numbers

pytestmark = pytest.mark.skipif(not exact_available(), reason="needs pinocchio with coal")
pytest.importorskip("rtree")  # trimesh's ray tests


def _model(name: str, **kwargs) -> CollisionModel:
    r = robot(name)
    return CollisionModel.from_urdf(r.urdf_path, r.end, r.base, **kwargs)


@pytest.fixture(scope="module")
def ur5():
    return _model("ur5", srdf="acm")


def _configs(model: CollisionModel, B: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.chain.lower, model.chain.upper
    return lo + (hi - lo) * torch.rand(B, model.n, generator=g, dtype=torch.float64)


# ---------------------------------------------------------------------------------------------- the reference
def _elements(model: CollisionModel) -> dict[str, list[trimesh.Trimesh]]:
    """Per link its elements as trimesh meshes in the link frame: mesh files loaded and scaled, boxes."""
    out = {}
    for link, shapes in model.geometry.shapes.items():
        meshes = []
        for s in shapes:
            if s.kind == "box":
                m = trimesh.creation.box(extents=2 * np.asarray(s.half))
            else:
                assert s.kind == "mesh", f"the reference knows meshes and boxes, not a {s.kind}"
                m = trimesh.load(str(s.path), force="mesh")
                m.apply_scale(s.scale)
            m.apply_transform(s.origin)
            meshes.append(m)
        out[link] = meshes
    return out


def _segment_distances(P0, P1, Q0, Q1) -> np.ndarray:
    """Distances between segments ``P0 P1`` and ``Q0 Q1`` (``(k, 3)`` each), clamped closest points."""
    u, v, w = P1 - P0, Q1 - Q0, P0 - Q0
    a, b, c = (u * u).sum(1), (u * v).sum(1), (v * v).sum(1)
    d, e = (u * w).sum(1), (v * w).sum(1)
    den = np.maximum(a * c - b * b, 1e-300)
    s = np.clip((b * e - c * d) / den, 0, 1)
    t = np.clip((b * s + e) / np.maximum(c, 1e-300), 0, 1)
    s = np.clip((b * t - d) / np.maximum(a, 1e-300), 0, 1)
    return np.linalg.norm(w + s[:, None] * u - t[:, None] * v, axis=1)


def _crosses(A: trimesh.Trimesh, B: trimesh.Trimesh) -> bool:
    """Whether an edge of ``A`` crosses a triangle of ``B`` (ray from one end, hit within the edge's length)."""
    e = A.vertices[A.edges_unique]
    d = e[:, 1] - e[:, 0]
    length = np.linalg.norm(d, axis=1)
    keep = length > 0
    o, d, length = e[keep, 0], d[keep] / length[keep, None], length[keep]
    hits, rays, _ = B.ray.intersects_location(o, d, multiple_hits=True)
    return bool(len(rays) and (np.linalg.norm(hits - o[rays], axis=1) <= length[rays] + 1e-12).any())


def mesh_distance(A: trimesh.Trimesh, B: trimesh.Trimesh) -> float:
    """Distance between two triangle surfaces (0 where they touch), see the module docstring."""
    if _crosses(A, B) or _crosses(B, A):
        return 0.0
    dA = trimesh.proximity.closest_point(B, A.vertices)[1]
    dB = trimesh.proximity.closest_point(A, B.vertices)[1]
    best = min(dA.min(), dB.min())
    edges = []
    for M, dv in ((A, dA), (B, dB)):  # an edge nearer than `best` has an end within best + half its length
        E = M.edges_unique
        half = np.linalg.norm(M.vertices[E[:, 0]] - M.vertices[E[:, 1]], axis=1) / 2
        edges.append(M.vertices[E[np.minimum(dv[E[:, 0]], dv[E[:, 1]]) - half <= best]])
    (ea, eb) = edges
    i, j = np.repeat(np.arange(len(ea)), len(eb)), np.tile(np.arange(len(eb)), len(ea))
    if len(i):
        best = min(best, _segment_distances(ea[i, 0], ea[i, 1], eb[j, 0], eb[j, 1]).min())
    return float(best)


def _contained(A: trimesh.Trimesh, B: trimesh.Trimesh) -> bool:
    """Whether a vertex of one lies inside the other (ray parity; apart surfaces make one vertex enough per body)."""
    return any(bool(M.is_watertight and M.contains(N.vertices).any()) for M, N in ((A, B), (B, A)))


class Reference:
    def __init__(self, model: CollisionModel) -> None:
        self.model, self.elements = model, _elements(model)

    def pair(self, q: torch.Tensor, a: str, b: str) -> tuple[float, bool]:
        """Surface distance and containment of links ``a, b`` at one configuration ``q (n,)``."""
        T = dict(zip(self.model.link_names, self.model.link_poses(q[None])[0].numpy()))
        A = [m.copy().apply_transform(T[a]) for m in self.elements[a]]
        B = [m.copy().apply_transform(T[b]) for m in self.elements[b]]
        return (min(mesh_distance(x, y) for x in A for y in B), any(_contained(x, y) for x in A for y in B))


# ---------------------------------------------------------------------------------------------- UR5, automatic matrix
def test_ur5_rows_freed_by_the_meshes_are_free_by_the_reference_and_crossings_stay(ur5):
    q = _configs(ur5, 48, seed=3)
    hulls = ur5.narrow_phase.geometry(ur5)
    hull_d = hulls.self_distances(q, ur5.self_pairs)
    by_meshes = ur5.is_free(q).numpy()
    hulls_only = copy.deepcopy(ur5)
    hulls_only.narrow_phase = NarrowPhase(meshes=False)
    by_hulls = hulls_only.is_free(q).numpy()
    assert not (by_hulls & ~by_meshes).any()  # the meshes only free more
    assert torch.equal(copy.deepcopy(ur5).is_free(q), ur5.is_free(q))  # a copy keeps the setting
    assert (by_hulls == (hull_d > 0).all(1)).all()
    ref = Reference(ur5)
    freed = np.flatnonzero(by_meshes & ~by_hulls)
    crossing = []
    assert len(freed) >= 5, "a seed with rows whose hulls overlap where the meshes are apart"
    for b in range(len(q)):
        for p in np.flatnonzero(hull_d[b] <= 0):
            distance, contained = ref.pair(q[b], *ur5.self_pairs[p])
            if by_meshes[b]:  # every pair the hulls call colliding is apart by the reference
                assert distance > 0 and not contained, (b, ur5.self_pairs[p], distance)
            elif distance == 0 or contained:
                crossing.append(b)
    # the rows the meshes keep colliding: each has a pair whose meshes cross by the reference
    kept = set(np.flatnonzero(~by_meshes).tolist())
    assert kept and kept == set(crossing)


def test_a_pair_of_ur5_links_hulls_overlapping_meshes_apart_is_freed_at_margins_below_their_distance(ur5):
    q = _configs(ur5, 48, seed=3)
    g = ur5.narrow_phase.geometry(ur5)
    hull_d = g.self_distances(q, ur5.self_pairs)
    ref = Reference(ur5)
    found = None
    for b, p in zip(*np.nonzero(hull_d <= -2e-3)):
        distance, contained = ref.pair(q[b], *ur5.self_pairs[p])
        if distance > 0.01 and not contained:
            found = b, ur5.self_pairs[p], distance, hull_d[b, p]
            break
    assert found is not None
    b, pair, distance, depth = found
    # a negative margin below the hulls' depth: the hulls alone free it too; the meshes need more than 0 apart
    for margin, free in ((0.0, True), (distance - 2e-3, True), (distance + 2e-3, False), (depth + 1e-3, True)):
        answers, asked = g.free_rows(q[b:b + 1], [[pair]], margin)
        assert answers == [free] and asked >= 1, (pair, margin, distance)
        assert g.free_rows(q[b:b + 1], [[pair]], margin, meshes=False)[0] == [False]
    assert g.free_rows(q[b:b + 1], [[pair]], depth - 1e-3) == ([True], 0)  # the hulls free it: no mesh asked


# ---------------------------------------------------------------------------------------------- containment
def _hollow_cube(outer: float, inner: float) -> trimesh.Trimesh:
    """A cube with a cubic cavity: two closed surfaces, the inner one facing in."""
    cavity = trimesh.creation.box(extents=[inner] * 3)
    cavity.invert()
    return trimesh.util.concatenate([trimesh.creation.box(extents=[outer] * 3), cavity])


def _bvh(mesh: trimesh.Trimesh):
    import coal

    vertices, faces = coal.StdVec_Vec3s(), coal.StdVec_Triangle()
    for v in np.asarray(mesh.vertices, dtype=np.float64):
        vertices.append(v)
    for f in mesh.faces:
        faces.append(coal.Triangle(int(f[0]), int(f[1]), int(f[2])))
    m = coal.BVHModelOBBRSS()
    m.beginModel(len(mesh.faces), len(mesh.vertices))
    m.addSubModel(vertices, faces)
    m.endModel()
    return m


def _placed(x: float):
    import coal

    return coal.Transform3s(np.eye(3), np.array([x, 0.0, 0.0]))


def test_winding_numbers_tell_inside_from_outside_cavities_and_holes():
    shell = _hollow_cube(0.3, 0.2)
    points = np.array([[0.0, 0, 0], [0.125, 0, 0], [0.4, 0, 0], [0.12, 0.12, 0.12]])
    w = winding_numbers(shell.triangles, points)
    expected = shell.contains(points)  # trimesh's ray parity
    assert list(np.abs(w) >= 0.5) == list(expected) == [False, True, False, True]
    open_box = trimesh.creation.box(extents=[0.2] * 3)
    open_box.update_faces(np.arange(len(open_box.faces)) >= 2)  # one side missing
    assert not open_box.is_watertight
    assert abs(winding_numbers(open_box.triangles, np.zeros((1, 3)))[0]) >= 0.5  # still inside (5 of 6 sides)
    t = TriangleMesh(_bvh(shell))
    assert len(t.witnesses) == 2 and t.watertight


def test_a_solid_inside_another_is_in_collision_though_the_surfaces_are_apart():
    import coal

    shell, small = _hollow_cube(0.3, 0.2), trimesh.creation.box(extents=[0.02] * 3)
    meshes = [_bvh(shell), _bvh(small), None]
    ball = coal.Sphere(0.005)
    decider = MeshDecider(coal, meshes, [None, None, ball])
    for x, free in ((0.0, True), (0.125, False), (0.3, True), (0.1, False)):  # cavity, in the wall, out, across
        placements = [_placed(0.0), _placed(x), _placed(x)]
        assert decider.free(0, 1, placements, 0.0) == free, x
        assert decider.free(0, 2, placements, 0.0) == free, x  # a primitive inside the wall
        assert decider.free(1, 0, placements, 0.0) == free, x  # either order
    assert not decider.free(0, 1, [_placed(0.0), _placed(0.0)], 0.09)  # cavity wall within the margin
    # two bodies, the first outside the shell, the second in its wall: every body has its witness
    pair = trimesh.util.concatenate([small.copy().apply_translation([-0.5, 0, 0]), small])
    two = MeshDecider(coal, [meshes[0], _bvh(pair)], [None, None])
    assert len(two.triangles(1).witnesses) == 2
    assert two.free(0, 1, [_placed(0.0), _placed(0.3)], 0.0)  # -0.2 and 0.3: both outside
    assert not two.free(0, 1, [_placed(0.0), _placed(0.125)], 0.0)  # -0.375 outside, 0.125 in the wall
    assert not decider.decidable(2, 2)  # two primitives: the exact distance decides alone
    big = coal.Box(1.0, 1.0, 1.0)  # a mesh inside a primitive is a contact for coal
    assert not MeshDecider(coal, [_bvh(small), None], [None, big]).free(0, 1, [_placed(0.0), _placed(0.0)], 0.0)


URDF = textwrap.dedent("""\
    <robot name="shell">
      <link name="base"/>
      <link name="shell">
        <collision><geometry><mesh filename="{path}"/></geometry></collision>
      </link>
      <link name="tip"/>
      <joint name="slide" type="prismatic">
        <parent link="base"/><child link="shell"/><axis xyz="1 0 0"/>
        <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/>
      </joint>
      <joint name="fixed" type="fixed"><parent link="shell"/><child link="tip"/></joint>
    </robot>
    """)


def test_a_world_box_in_the_cavity_is_free_in_the_wall_or_around_the_shell_is_not(tmp_path):
    path = tmp_path / "shell.stl"
    _hollow_cube(0.3, 0.2).export(path)
    urdf = tmp_path / "shell.urdf"
    urdf.write_text(URDF.format(path=path))
    model = CollisionModel.from_urdf(urdf, "tip", "base", srdf=None, max_overshoot=0.04,
                                     obstacles=[Box([0, 0, 0], [0.01] * 3)])
    q = torch.tensor([[0.0], [-0.125], [0.4]], dtype=torch.float64)  # in the cavity, in the wall, outside
    assert model.is_free(q).tolist() == [True, False, True]
    assert model.narrow_phase.stats["pairs_meshes"] >= 2
    model.narrow_phase.meshes = False  # hulls alone: the cube's hull holds the box
    assert model.is_free(q).tolist() == [False, False, True]
    model.narrow_phase.meshes = True
    model.set_obstacles([Box([0, 0, 0], [0.4] * 3), Sphere([0.0, 0, 0], 0.02)])
    assert model.is_free(q).tolist() == [False, False, False]  # the big box holds the shell
    model.set_obstacles([Sphere([0.0, 0, 0], 0.02)])
    assert model.is_free(q).tolist() == [True, False, True]
    assert model.is_free(q, margin=0.085).tolist() == [False, False, True]  # the cavity wall is 0.08 away
