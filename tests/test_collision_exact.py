"""Exact mesh geometry (collision/exact.py) and the narrow phase (collision/narrow.py) on third-party robots.

References, independent of the code under test (no coal, no pinocchio):

* poses: the model's own kinematics (``CollisionModel.link_poses``, torch) against pinocchio's in MeshGeometry;
* geometry: the model's own collision elements (trimesh-loaded, scaled hull vertices of ``model.geometry.shapes``;
  box corners; cylinders as inscribed and circumscribed 32-gon prisms) posed by ``link_poses``;
* distances: a linear program (scipy) for the max-norm distance ``d_inf`` between two such polytopes, with
  ``d_inf <= d <= sqrt(3) d_inf`` (``d_inf = 0``: they intersect), and trimesh's closest points of one hull's
  vertices on the other for an upper bound;
* the narrow phase on the hulls alone (``NarrowPhase(meshes=False)``; the meshes' test, the default, is in
  ``tests/test_collision_meshes.py``): a configuration it calls free must not be in collision by that reference on
  any pair the model checks (inner polytopes, which the hulls contain: intersecting, or ``sqrt(3) d_inf <= margin``).
"""
import copy
import math
import sys

import numpy as np
import pytest
import torch
import trimesh
from _third_party import robot

import torch_manifold as tm
from torch_manifold.collision import Box, Capsule, CollisionError, CollisionModel, PointCloud, Sphere
from torch_manifold.collision.exact import MeshGeometry, exact_available
from torch_manifold.collision.narrow import NarrowPhase
from torch_manifold.errors import ManifoldWarning
from torch_manifold.sampling.free_arcs import check_collision

scipy_optimize = pytest.importorskip("scipy.optimize")
scipy_spatial = pytest.importorskip("scipy.spatial")
SIDES = 32  # cylinders as prisms with this many sides


def _model(name: str, **kwargs) -> CollisionModel:
    r = robot(name)
    kwargs.setdefault("srdf", r.srdf_path)
    return CollisionModel.from_urdf(r.urdf_path, r.end, r.base, **kwargs)


def _hulls_only(model: CollisionModel) -> CollisionModel:
    """The narrow phase on the hulls alone (the reference here is the hulls; the meshes' second test, the default,
    is held in ``tests/test_collision_meshes.py``)."""
    model.narrow_phase = NarrowPhase(meshes=False)
    return model


@pytest.fixture(scope="module")
def talos():
    return _hulls_only(_model("talos"))


@pytest.fixture(scope="module")
def pr2():
    world = [Sphere([0.3, -0.5, 0.8], 0.08), Box([0.1, -0.6, 0.5], [0.08, 0.05, 0.1])]  # beside the right arm
    return _hulls_only(_model("pr2", obstacles=world,
                              joint_values={"l_shoulder_pan_joint": 0.5, "head_pan_joint": 0.7}))


def _configs(model: CollisionModel, B: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo, hi = model.chain.lower, model.chain.upper
    return lo + (hi - lo) * torch.rand(B, model.n, generator=g, dtype=torch.float64)


# ---------------------------------------------------------------------------------------------- the reference
def _prism(radius: float, length: float) -> np.ndarray:
    a = 2 * np.pi * np.arange(SIDES) / SIDES
    ring = np.stack((radius * np.cos(a), radius * np.sin(a)), 1)
    return np.concatenate([np.c_[ring, np.full(SIDES, z)] for z in (-length / 2, length / 2)])


def _corners(half: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half


def _polytopes(shape) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(inner, outer)`` in the shape frame: polytopes inside and around the element."""
    if shape.kind == "mesh":
        return shape.vertices, shape.vertices
    if shape.kind == "box":
        return _corners(shape.half), _corners(shape.half)
    if shape.kind == "cylinder":
        return _prism(shape.radius, shape.length), _prism(shape.radius / math.cos(math.pi / SIDES), shape.length)
    raise AssertionError(f"no reference polytope for a {shape.kind}")


def _ball(center: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    ico = trimesh.creation.icosphere(subdivisions=2)
    inner = np.asarray(ico.vertices) * radius
    face = np.abs(np.einsum("ij,ij->i", ico.face_normals, ico.triangles_center)).min()
    return inner + center, inner / face + center


def d_inf(A: np.ndarray, B: np.ndarray) -> float:
    """Max-norm distance between conv(A) and conv(B): min t over convex weights with |A^T l - B^T m| <= t."""
    na, nb = len(A), len(B)
    c = np.zeros(na + nb + 1)
    c[-1] = 1.0
    diff = np.c_[A.T, -B.T, np.zeros(3)]
    ub = np.r_[np.c_[diff[:, :-1], -np.ones(3)], np.c_[-diff[:, :-1], -np.ones(3)]]
    eq = np.zeros((2, na + nb + 1))
    eq[0, :na], eq[1, na:na + nb] = 1.0, 1.0
    res = scipy_optimize.linprog(c, A_ub=ub, b_ub=np.zeros(6), A_eq=eq, b_eq=[1, 1], bounds=(0, None),
                                 method="highs")
    assert res.status == 0
    return float(res.fun)


class Reference:
    """A model's elements as polytopes posed by its own kinematics; obstacles (Sphere, Box) as polytopes too."""

    def __init__(self, model: CollisionModel) -> None:
        self.model = model
        self.elements = {link: [(s.origin, *_polytopes(s)) for s in shapes]
                         for link, shapes in model.geometry.shapes.items()}
        self.world = []
        for ob in model.obstacles:
            if isinstance(ob, Sphere):
                self.world.append(_ball(ob.center.numpy(), ob.radius))
            else:
                assert isinstance(ob, Box)
                corners = _corners(ob.half_extents.numpy()) @ ob.rotation.numpy().T + ob.center.numpy()
                self.world.append((corners, corners))

    def posed(self, q: torch.Tensor) -> list[dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
        """Per configuration of ``q: (B, n)``, per link, its elements' ``(inner, outer)`` world vertices."""
        out = []
        for T in self.model.link_poses(q).numpy():
            row = {}
            for k, link in enumerate(self.model.link_names):
                placed = []
                for origin, inner, outer in self.elements[link]:
                    M = T[k] @ origin
                    placed.append((inner @ M[:3, :3].T + M[:3, 3], outer @ M[:3, :3].T + M[:3, 3]))
                row[link] = placed
            out.append(row)
        return out

    def pair_status(self, A: list, B: list, margin: float) -> tuple[bool, bool]:
        """``(colliding, free)`` of two lists of ``(inner, outer)`` polytopes at ``margin``, each proven (both
        False when the bounds cannot tell)."""
        colliding, free = False, True
        for ia, oa in A:
            for ib, ob in B:
                ca, cb = oa.mean(0), ob.mean(0)
                reach = np.linalg.norm(oa - ca, axis=1).max() + np.linalg.norm(ob - cb, axis=1).max()
                gap = np.linalg.norm(ca - cb) - reach
                if gap > margin:
                    continue  # bounding balls of the outer polytopes are apart
                if d_inf(oa, ob) <= margin:
                    free = False
                    colliding = colliding or math.sqrt(3) * d_inf(ia, ib) <= margin
        return colliding, free

    def status(self, q: torch.Tensor, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """``(colliding, free)`` ``(B,)`` bool over the model's self pairs and world pairs (proven each)."""
        rows = self.posed(q)
        colliding, free = np.zeros(len(rows), bool), np.ones(len(rows), bool)
        for b, row in enumerate(rows):
            pairs = [(row[a], row[c]) for a, c in self.model.self_pairs]
            pairs += [(row[link], [w]) for link in self.model.link_names for w in self.world]
            for A, B in pairs:
                c, f = self.pair_status(A, B, margin)
                colliding[b] |= c
                free[b] &= f
        return colliding, free


# ---------------------------------------------------------------------------------------------- MeshGeometry
def test_link_poses_follow_the_model_with_continuous_prismatic_and_held_joints(pr2, talos):
    # PR2: two continuous joints in the chain (pinocchio's (cos, sin)), the prismatic torso, held left arm and head
    for model in (pr2, talos):
        g = MeshGeometry.from_model(model)
        assert g.link_names == model.link_names
        q = _configs(model, 6, seed=1)
        q[:, model.chain.periodic] += 2.5  # continuous joints well past pi
        assert np.abs(g.link_poses(q) - model.link_poses(q).numpy()).max() < 1e-12


def _upper(A: np.ndarray, B: np.ndarray) -> float:
    """An upper bound of the distance of conv(A) and conv(B): closest points of each one's vertices on the other."""
    ha, hb = trimesh.convex.convex_hull(A), trimesh.convex.convex_hull(B)
    return float(min(trimesh.proximity.closest_point(hb, A)[1].min(), trimesh.proximity.closest_point(ha, B)[1].min()))


def test_self_and_world_distances_are_bounded_by_the_reference(pr2):
    # every near mesh pair of a few configurations: d_inf <= d <= min(sqrt(3) d_inf, closest vertex bound)
    g = MeshGeometry.from_model(pr2).set_obstacles(pr2.obstacles)
    ref = Reference(pr2)
    q = _configs(pr2, 4, seed=2)
    meshes = [(a, b) for a, b in pr2.self_pairs
              if all(s.kind == "mesh" for link in (a, b) for s in pr2.geometry.shapes[link])
              and len(pr2.geometry.shapes[a]) == len(pr2.geometry.shapes[b]) == 1]
    D = g.self_distances(q, meshes)
    assert D.shape == (4, len(meshes)) and D.dtype == np.float64
    rows, checked = ref.posed(q), 0
    for b, p in zip(*np.nonzero(D < 0.15)):
        (_, A), = rows[b][meshes[p][0]]
        (_, B), = rows[b][meshes[p][1]]
        lo = d_inf(A, B)
        hi = math.sqrt(3) * lo if lo == 0 else min(math.sqrt(3) * lo, _upper(A, B))
        assert lo - 1e-7 <= max(D[b, p], 0.0) <= hi + 1e-7, (meshes[p], D[b, p], lo, hi)
        checked += 1
    assert checked >= 20
    single = [link for link in pr2.link_names
              if [s.kind for s in pr2.geometry.shapes[link]] == ["mesh"]]
    W = g.world_distances(q, [(link, o) for link in single for o in range(2)]).reshape(4, len(single), 2)
    checked = 0
    for b, k, o in zip(*np.nonzero(W < 0.25)):
        (_, A), = rows[b][single[k]]
        inner, outer = ref.world[o]  # ball inside / around the sphere obstacle; the box's corners
        lo, hi = d_inf(A, outer), min(math.sqrt(3) * d_inf(A, inner), _upper(A, inner))
        assert lo - 1e-7 <= max(W[b, k, o], 0.0) <= hi + 1e-7, (single[k], o, W[b, k, o], lo, hi)
        checked += 1
    assert checked >= 6


def test_capsules_are_swept_balls_along_their_segment(pr2):
    a, b = np.array([0.5, -0.5, 0.7]), np.array([0.7, -0.2, 1.0])
    along = [Sphere(a + t * (b - a), 0.03) for t in np.linspace(0, 1, 201)]
    g = MeshGeometry.from_model(pr2).set_obstacles([Capsule(a, b, 0.03), *along])
    q = _configs(pr2, 3, seed=8)
    links = ["r_forearm_link", "r_upper_arm_link", "r_gripper_palm_link"]
    W = g.world_distances(q, [(link, o) for link in links for o in range(202)]).reshape(3, 3, 202)
    step = np.linalg.norm(b - a) / 200
    balls = W[..., 1:].min(-1)
    assert (W[..., 0] <= balls + 1e-7).all() and (balls <= W[..., 0] + step / 2 + 1e-7).all()


def test_bad_pairs_and_missing_pinocchio_are_refused(pr2, monkeypatch):
    g = MeshGeometry.from_model(pr2)
    with pytest.raises(CollisionError, match="not one of the links"):
        g.self_distances(_configs(pr2, 1, 0), [("r_forearm_link", "no_such_link")])
    with pytest.raises(CollisionError, match="shape"):
        g.self_distances(torch.zeros(2, pr2.n + 1), pr2.self_pairs[:1])
    with pytest.raises(CollisionError, match="NaN"):
        g.self_distances(torch.full((1, pr2.n), float("nan")), pr2.self_pairs[:1])
    g.set_obstacles([PointCloud([[0.5, 0.0, 0.5]], 0.02)])
    with pytest.raises(CollisionError, match="PointCloud"):
        g.world_distances(_configs(pr2, 1, 0), [("r_forearm_link", 0)])
    monkeypatch.setitem(sys.modules, "pinocchio", None)  # import pinocchio raises ImportError
    assert not exact_available()
    with pytest.raises(CollisionError, match="pip install pin"):
        MeshGeometry.from_model(pr2)
    with pytest.raises(CollisionError, match="narrow_phase=True"):
        NarrowPhase.configured(True)
    assert NarrowPhase.configured(None) is None
    quiet = copy.deepcopy(pr2)  # a model made where pinocchio imported but its geometry cannot be built now
    q = _configs(pr2, 16, seed=4)
    with pytest.warns(ManifoldWarning, match="spheres decide alone"):
        free = quiet.is_free(q)
    assert torch.equal(free, quiet(q) > 0) and quiet.hard_test.startswith("spheres (the narrow phase failed")
    quiet.narrow_phase.required = True
    quiet.narrow_phase.failed = None
    with pytest.raises(CollisionError, match="pip install pin"):
        quiet.is_free(q)


# ---------------------------------------------------------------------------------------------- the narrow phase
@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_narrow_phase_never_frees_what_the_reference_calls_colliding(pr2, margin):
    q = _configs(pr2, 24, seed=4)
    spheres = (pr2(q) > margin).numpy()
    free = pr2.is_free(q, margin).numpy()
    colliding, exact_free = Reference(pr2).status(q, margin)
    assert not (free & colliding).any()  # never unsafe
    assert not (spheres & ~free).any()  # the spheres' free rows stay free
    assert (free & ~spheres).sum() >= (3 if margin == 0 else 1)  # and rows in the band are freed
    assert (exact_free & ~free).sum() <= 0.05 * exact_free.sum() + 1
    assert np.array_equal(free, _exact_decision(pr2, q, margin))  # past its band a pair is in collision


def _exact_decision(model: CollisionModel, q: torch.Tensor, margin: float) -> np.ndarray:
    """``(B,)`` free by exact hull distances of every pair (MeshGeometry, no sphere in the loop)."""
    g = MeshGeometry.from_model(model).set_obstacles(model.obstacles)
    free = g.self_distances(q, model.self_pairs).min(1) > margin
    if model.obstacles:
        world = [(link, o) for link in model.link_names for o in range(len(model.obstacles))]
        free &= g.world_distances(q, world).min(1) > margin
    return free


def test_a_self_pair_deep_in_its_band_is_decided_exactly(pr2):
    # PR2's base and right elbow: spheres 57 mm into each other, the hulls 12.6 mm apart (band 90 mm)
    model = copy.deepcopy(pr2).set_obstacles([])
    q = _configs(model, 200, seed=0)[176:177]
    pair = model.self_pairs.index(("base_link", "r_elbow_flex_link"))
    spheres, _ = model.narrow_phase.pair_clearances(model, q)
    band = model.overshoot["base_link"] + model.overshoot["r_elbow_flex_link"]
    colliding, free = Reference(model).status(q, 0.0)
    assert float(spheres[0, pair]) < -0.5 * band and free.all() and not colliding.any()
    assert bool(model.is_free(q).all())


def test_talos_arm_is_free_where_its_meshes_are(talos):
    # the spheres put arm_left_3_link / arm_left_5_link in contact wherever the arm folds: nothing is free
    q = _configs(talos, 16, seed=5)
    spheres = talos(q) > 0
    free = talos.is_free(q)
    colliding, exact_free = Reference(talos).status(q, 0.0)
    assert int(spheres.sum()) <= 1 and free.float().mean() > 0.7
    assert not (free.numpy() & colliding).any() and (exact_free & ~free.numpy()).sum() <= 1
    assert np.array_equal(free.numpy(), _exact_decision(talos, q, 0.0))
    ok, dist = check_collision(talos, q)  # what collision-aware sampling and the planners ask
    assert torch.equal(ok, free) and torch.equal(dist, talos(q))
    single = talos.is_free(q[int(free.nonzero()[0, 0])])
    assert single.shape == () and bool(single)


def test_collision_aware_sampling_finds_free_arcs_on_talos(talos):
    r = robot("talos")
    task = tm.ChainTask.from_urdf(str(r.urdf_path), end_link=r.end, base_link=r.base, kind="pose")
    q = _configs(talos, 8, seed=9)
    q_star = q[talos.is_free(q)][:1]  # a free configuration: its manifold has free arcs
    target = task(q_star)[0]
    spheres = copy.deepcopy(talos)
    spheres.narrow_phase = None  # the spheres alone: the arm's own links collide on the whole manifold
    alone = tm.sample_manifold(task, target, step=0.3, seed=0, collision=spheres)
    s = tm.sample_manifold(task, target, step=0.3, seed=0, collision=talos)
    assert int(alone.free.sum()) == 0 and int(s.free.sum()) > 0 and int(s.free_component.max()) >= 0
    assert bool(talos.is_free(s.q[s.free]).all()) and bool(talos.is_free(q_star).all())


def test_point_clouds_stay_on_the_spheres_and_the_option_turns_it_off(pr2):
    q = _configs(pr2, 24, seed=6)
    spheres = _model("pr2", obstacles=pr2.obstacles, narrow_phase=False,
                     joint_values={"l_shoulder_pan_joint": 0.5, "head_pan_joint": 0.7})
    assert spheres.hard_test == "spheres" and pr2.hard_test == "spheres + exact narrow phase"
    assert torch.equal(spheres.is_free(q), spheres(q) > 0)
    with pytest.raises(CollisionError, match="narrow_phase must be"):
        NarrowPhase.configured("yes")
    q0 = q[spheres.is_free(q)][:1]  # free of itself and of the world
    point = _point_in_the_band(pr2, q0, "r_forearm_link", radius=0.001)
    ball = copy.deepcopy(pr2).set_obstacles([Sphere(point, 0.001)])
    cloud = copy.deepcopy(pr2).set_obstacles([PointCloud(point[None], 0.001)])
    deep = -0.5 * pr2.overshoot["r_forearm_link"]
    assert float(ball(q0)) < deep and float(cloud(q0)) < deep  # the spheres reach it, past half their band
    assert bool(ball.is_free(q0)) and not bool(cloud.is_free(q0))  # a ball is decided exactly, a cloud is not


def _point_in_the_band(model: CollisionModel, q: torch.Tensor, link: str, radius: float) -> np.ndarray:
    """The point ``radius`` + 1 mm or more outside the link's hull (on a ray from its centre; proven by a facet
    plane) that its spheres reach deepest, over 2000 directions."""
    (_, V), = Reference(model).posed(q)[0][link]
    hull = scipy_spatial.ConvexHull(V)
    n, b = hull.equations[:, :3], hull.equations[:, 3]
    centre = V.mean(0)
    X = model.sphere_centres(q)[0].numpy()
    own = (model.sphere_link == model.link_names.index(link)).numpy()
    U = np.random.default_rng(0).standard_normal((2000, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    along = U @ n.T  # (directions, facets)
    reach = np.where(along > 0, -(n @ centre + b) / np.where(along > 0, along, 1.0), np.inf).min(1)
    P = centre + (reach + radius + 1.5e-3)[:, None] * U
    gap = (P @ n.T + b).max(1)  # the distance to the hull is at least the largest facet-plane gap
    depth = (np.linalg.norm(P[:, None] - X[own], axis=-1) - model.radii[own].numpy()).min(1) - radius
    depth[gap <= radius + 1e-3] = np.inf
    return P[int(np.argmin(depth))]


def test_copies_and_float32_models_decide_the_same_way(pr2):
    q = _configs(pr2, 24, seed=7)
    free = pr2.is_free(q)
    assert torch.equal(copy.deepcopy(pr2).is_free(q), free)
    free32 = copy.deepcopy(pr2).to(torch.float32).is_free(q.float())
    assert free32.dtype == torch.bool and (free32 != free).sum() <= 1  # float32 rounds a few 1e-7 m
