"""CollisionModel on our Panda: poses against yourdfpy, values against a numpy brute force, known answers,
finite-difference gradients, batching/dtype behaviour, pair rules and errors."""
import logging
import math

import numpy as np
import pytest
import torch
import yourdfpy
from _numeric import central_differences

from torch_manifold import robots
from torch_manifold.collision import Box, Capsule, CollisionError, CollisionModel, PointCloud, Sphere
from torch_manifold.errors import ManifoldError

PANDA = robots.urdf_path("panda")
FOLDED = [0.0, 0.3, 0.0, -2.9, 0.0, 0.4, 0.0]  # hand folded onto link 1 (Drake: -0.021 m)
READY = [0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398]


@pytest.fixture(scope="module")
def model():
    return CollisionModel.from_task(robots.load("panda"))


@pytest.fixture(scope="module")
def urdf():
    return yourdfpy.URDF.load(str(PANDA))


def _configs(B, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([-2.9, -1.76, -2.9, -3.07, -2.9, -0.01, -2.9])
    hi = torch.tensor([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9])
    return (lo + (hi - lo) * torch.rand(B, 7, generator=g)).double()


def _link_transforms(urdf, model, q, fingers=0.0):
    """``{link: (B, 4, 4)}`` by yourdfpy's own forward kinematics (independent of the model)."""
    out = {name: [] for name in model.link_names}
    for row in q.numpy():
        cfg = {f"panda_joint{i + 1}": float(v) for i, v in enumerate(row)}
        cfg["panda_finger_joint1"] = fingers
        urdf.update_cfg(cfg)
        for name in out:
            out[name].append(urdf.get_transform(name))
    return {k: np.array(v) for k, v in out.items()}


def _world_spheres(urdf, model, q):
    """Sphere centres ``(B, S, 3)`` from yourdfpy link poses and the fitted link-frame centres."""
    T = _link_transforms(urdf, model, q)
    geo = model.geometry
    X = np.zeros((len(q), len(geo.radii), 3))
    for s, (c, link) in enumerate(zip(geo.centres, geo.sphere_link)):
        Tl = T[model.link_names[link]]
        X[:, s] = Tl[:, :3, :3] @ c + Tl[:, :3, 3]
    return X


def _np_box_sdf(x, c, R, h):
    p = (x - c) @ R
    e = np.abs(p) - h
    return np.linalg.norm(np.maximum(e, 0), axis=-1) + np.minimum(e.max(-1), 0)


def _np_world(X, radii, obstacles):
    cols = []
    for ob in obstacles:
        if isinstance(ob, Sphere):
            cols.append(np.linalg.norm(X - ob.center.numpy(), axis=-1) - ob.radius)
        elif isinstance(ob, PointCloud):
            cols.append((np.linalg.norm(X[..., None, :] - ob.points.numpy(), axis=-1) - ob.radius).min(-1))
        elif isinstance(ob, Box):
            cols.append(_np_box_sdf(X, ob.center.numpy(), ob.rotation.numpy(), ob.half_extents.numpy()))
        else:
            a, b = ob.a.numpy(), ob.b.numpy()
            t = np.clip(((X - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
            cols.append(np.linalg.norm(X - a - t[..., None] * (b - a), axis=-1) - ob.radius)
    return (np.stack(cols, -1) - radii[None, :, None]).min((1, 2))


def _world():
    R = torch.tensor(np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))[0])
    R = R if torch.det(R) > 0 else -R
    return [Sphere([0.45, 0.1, 0.5], 0.1), Box([0.3, -0.35, 0.35], [0.05, 0.1, 0.05], R),
            Capsule([0.5, 0.35, 0.1], [0.5, 0.3, 0.9], 0.04),
            PointCloud(torch.rand(12, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7)), 0.02)]


def test_link_poses_match_yourdfpy(model, urdf):
    q = _configs(6)
    T = model.link_poses(q).numpy()
    ref = _link_transforms(urdf, model, q)
    for i, name in enumerate(model.link_names):
        assert np.allclose(T[:, i], ref[name], atol=1e-10), name
    opened = CollisionModel.from_task(robots.load("panda"), joint_values={"panda_finger_joint1": 0.03})
    ref = _link_transforms(urdf, opened, q, fingers=0.03)  # the mimic finger follows in yourdfpy too
    T = opened.link_poses(q).numpy()
    for name in ("panda_leftfinger", "panda_rightfinger"):
        assert np.allclose(T[:, opened.link_names.index(name)], ref[name], atol=1e-10)
    assert opened.held_joints == {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # yourdfpy's collision scene calls a deprecated trimesh API
def test_spheres_contain_the_urdf_collision_geometry(model):
    """Every vertex of yourdfpy's collision meshes (posed by yourdfpy; cylinders as inscribed polygons, so their
    vertices lie on the true surface) is inside a sphere of its link, and every link with geometry is carried."""
    scene_urdf = yourdfpy.URDF.load(str(PANDA), build_collision_scene_graph=True, load_collision_meshes=True)
    with_geometry = {link.name for link in scene_urdf.robot.links if link.collisions}
    assert set(model.link_names) == with_geometry
    q = _configs(4, seed=8)
    X = model.sphere_centres(q).numpy()
    radii, owner = model.radii.numpy(), model.geometry.sphere_link
    scene = scene_urdf.collision_scene
    for b, row in enumerate(q.numpy()):
        cfg = {f"panda_joint{i + 1}": float(v) for i, v in enumerate(row)}
        scene_urdf.update_cfg({**cfg, "panda_finger_joint1": 0.0})
        seen = set()
        for node in scene.graph.nodes_geometry:
            T, geom = scene.graph[node]
            link = scene.graph.transforms.parents[node]
            mine = owner == model.link_names.index(link)
            V = np.asarray(scene.geometry[geom].vertices) @ T[:3, :3].T + T[:3, 3]
            gap = (np.linalg.norm(V[:, None] - X[b, mine][None], axis=-1) - radii[mine]).min(1)
            assert gap.max() <= 1e-9, link
            seen.add(link)
        assert seen == with_geometry


def test_values_match_a_numpy_brute_force(model, urdf):
    world = _world()
    m = CollisionModel.from_task(robots.load("panda"), obstacles=world)
    q = _configs(40, seed=1)
    X = _world_spheres(urdf, m, q)
    radii = m.radii.numpy()
    d = m.distances(q)
    assert np.allclose(d.world.numpy(), _np_world(X, radii, world), atol=1e-9)
    self_ref = np.full(len(q), np.inf)
    link = m.geometry.sphere_link
    for a, b in m.self_pairs:
        ia, ib = np.nonzero(link == m.link_names.index(a))[0], np.nonzero(link == m.link_names.index(b))[0]
        D = np.linalg.norm(X[:, ia, None] - X[:, None, ib], axis=-1) - radii[ia][:, None] - radii[ib][None]
        self_ref = np.minimum(self_ref, D.min((1, 2)))
    assert np.allclose(d.self_.numpy(), self_ref, atol=1e-9)
    assert torch.equal(m(q), torch.minimum(d.world, d.self_))


def test_sphere_touching_a_link_and_a_box_around_the_gripper(model, urdf):
    q = torch.tensor([READY], dtype=torch.float64)
    T7 = _link_transforms(urdf, model, q)["panda_link7"][0]
    p = T7[:3, :3] @ np.array([0.05, 0.0, 0.05]) + T7[:3, 3]  # on link 7's cylinder mantle (r 0.05, centre z 0.05)
    n = T7[:3, 0]  # its outward normal there
    delta = model.max_overshoot
    for gap in (0.0, 0.1):
        ball = Sphere(p + (0.04 + gap) * n, 0.04)
        m = CollisionModel.from_task(robots.load("panda"), obstacles=[ball], self_collision=False)
        d = float(m(q))
        assert gap - model.overshoot["panda_link7"] - 1e-9 <= d <= gap + 1e-12  # conservative, within the bound
    Th = _link_transforms(urdf, model, q)["panda_hand"][0]
    box = Box(Th[:3, :3] @ np.array([0, 0, 0.05]) + Th[:3, 3], [0.15, 0.15, 0.15], torch.tensor(Th[:3, :3]))
    m = CollisionModel.from_task(robots.load("panda"), obstacles=[box], self_collision=False)
    d = m.distances(q)
    assert float(d.world) < -0.1 and int(d.world_obstacle) == 0  # penetration: hand spheres deep inside the box
    assert m.link_names[int(d.world_link)] in ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7")
    assert delta < 0.03



@pytest.mark.parametrize("smooth", [None, 0.01])
def test_gradients_match_central_differences(smooth):
    m = CollisionModel.from_task(robots.load("panda"), obstacles=_world())
    q = _configs(12, seed=2)
    q = torch.cat((q, torch.tensor([FOLDED], dtype=torch.float64)))
    x = q.clone().requires_grad_(True)
    m(x, smooth=smooth).sum().backward()
    assert torch.isfinite(x.grad).all()
    assert torch.allclose(x.grad, central_differences(lambda y: m(y, smooth=smooth), q), atol=1e-6)
    assert torch.autograd.gradcheck(lambda y: m(y, smooth=smooth), (q[:2].clone().requires_grad_(True),))


def test_gradient_inside_a_box_is_finite_and_correct():
    q = torch.tensor([READY], dtype=torch.float64) + torch.tensor([0.3, 0.1, 0.0, 0.0, 0.2, 0.0, 0.3])  # no tie
    box = Box([0.3, 0.0, 0.5], [0.5, 0.5, 0.5])
    m = CollisionModel.from_task(robots.load("panda"), obstacles=[box], self_collision=False)
    x = q.clone().requires_grad_(True)
    d = m(x)
    d.backward()
    assert float(d.detach()) < 0 and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert torch.allclose(x.grad, central_differences(m, q), atol=1e-6)


def test_smooth_min_is_a_lower_bound(model):
    m = CollisionModel.from_task(robots.load("panda"), obstacles=_world())
    q = _configs(20, seed=4)
    hard = m(q)
    pairs = m.num_spheres * 15 + m.num_self_pairs
    for t in (0.05, 0.005, 0.0005):
        soft = m(q, smooth=t)
        assert (soft <= hard + 1e-12).all() and (hard - soft <= t * math.log(pairs) + 1e-12).all()


def test_batching_dtype_and_world_replacement(model):
    q = _configs(9, seed=5)
    m = CollisionModel.from_task(robots.load("panda"), obstacles=_world(), chunk=4)
    full = CollisionModel.from_task(robots.load("panda"), obstacles=_world(), narrow_phase=False)  # spheres alone
    assert torch.allclose(m(q), full(q), atol=1e-12)
    single = full(q[0])
    assert single.shape == () and torch.allclose(single, full(q[:1])[0])
    assert full.is_free(q).dtype == torch.bool and torch.equal(full.is_free(q, 0.05), full(q) > 0.05)
    check = full.free_fn(margin=0.01)
    assert torch.equal(check(q), full(q) > 0.01)
    f32 = CollisionModel.from_task(robots.load("panda"), obstacles=_world()).to(torch.float32)
    assert f32(q).dtype == torch.float32 and torch.allclose(f32(q).double(), full(q), atol=2e-4)
    built32 = CollisionModel.from_urdf(robots.urdf_path("panda"), end_link="panda_link8", obstacles=_world(),
                                       dtype=torch.float32)  # a float32 chain from the start (its offsets in float64)
    assert built32(q.float()).dtype == torch.float32
    assert torch.allclose(built32(q.float()).double(), full(q), atol=2e-4)
    W, radii = full._W, full.radii
    full.set_obstacles([Sphere([5.0, 0, 0], 0.1)])
    assert full._W is W and full.radii is radii and len(full.obstacles) == 1
    assert torch.allclose(full.distances(q).world, m.distances(q).world) is False
    empty = CollisionModel.from_task(robots.load("panda"), self_collision=False)
    assert torch.isinf(empty(q)).all() and empty.num_self_pairs == 0
    assert "nothing to check" in empty.explain(q[:1])[0]


def test_self_collision_pairs_and_srdf(model):
    names = set(model.self_pairs)
    assert model.srdf is not None and str(model.srdf).endswith("panda.srdf")
    assert ("panda_link5", "panda_link7") not in names and ("panda_link0", "panda_link2") not in names
    assert ("panda_link1", "panda_hand") in names
    assert model.excluded_pairs[("panda_link6", "panda_hand")] == "adjacent"
    assert model.excluded_pairs[("panda_link7", "panda_hand")] == "same body"
    bare = CollisionModel.from_task(robots.load("panda"), srdf=None)
    assert len(bare.self_pairs) > len(model.self_pairs) and ("panda_link5", "panda_link7") in bare.self_pairs
    text = '<robot name="p"><disable_collisions link1="panda_link1" link2="panda_hand" reason="test"/></robot>'
    one = CollisionModel.from_task(robots.load("panda"), srdf=text, allowed_collisions=[("panda_link0", "panda_link5")])
    assert ("panda_link1", "panda_hand") not in one.self_pairs and ("panda_link0", "panda_link5") not in one.self_pairs
    assert len(one.self_pairs) == len(bare.self_pairs) - 2
    q = torch.tensor([FOLDED, READY], dtype=torch.float64)
    d = model.distances(q)
    assert float(d.self_[0]) < 0 < float(d.self_[1])
    assert "panda_hand" in model.explain(q[:1])[0]


def test_skipped_links_held_joints_and_shorter_chains(caplog):
    with caplog.at_level(logging.DEBUG, logger="torch_manifold.collision.robot"):
        m = CollisionModel.from_urdf(PANDA, end_link="panda_link4")
    assert set(m.skipped_links) == {"panda_link8", "panda_hand_tcp"}
    assert "panda_link8" in caplog.text
    held = {"panda_joint5", "panda_joint6", "panda_joint7", "panda_finger_joint1", "panda_finger_joint2"}
    assert set(m.held_joints) == held
    assert m.excluded_pairs[("panda_link4", "panda_hand")] == "same body"  # all held beyond the chain: one rigid body
    urdf = yourdfpy.URDF.load(str(PANDA))
    q = _configs(3)[:, :4]
    T = m.link_poses(q).numpy()
    for b, row in enumerate(q.numpy()):
        urdf.update_cfg({**{f"panda_joint{i + 1}": float(v) for i, v in enumerate(row)}, "panda_finger_joint1": 0.0})
        assert np.allclose(T[b, m.link_names.index("panda_hand")], urdf.get_transform("panda_hand"), atol=1e-10)


@pytest.mark.parametrize("kwargs, match", [
    ({"max_overshoot": -0.01}, "max_overshoot"),
    ({"chunk": 0}, "chunk"),
    ({"smooth": -1.0}, "smooth"),
    ({"joint_values": {"panda_joint1": 0.0}}, "chain"),
    ({"joint_values": {"nope": 0.0}}, "unknown joint"),
    ({"links": ["nope"]}, "not below"),
    ({"allowed_collisions": [("panda_link1", "nope")]}, "allowed_collisions"),
    ({"srdf": "/no/such.srdf"}, "SRDF"),
    ({"obstacles": [object()]}, "obstacles"),
])
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(CollisionError, match=match):
        CollisionModel.from_task(robots.load("panda"), **kwargs)


def test_bad_configurations_raise(model):
    with pytest.raises(ManifoldError, match="7 columns"):
        model(torch.zeros(2, 6))
    with pytest.raises(ManifoldError, match="NaN"):
        model(torch.full((1, 7), float("nan")))
    with pytest.raises(ManifoldError):
        model.is_free(torch.zeros(2, 3, 7))
    text = PANDA.read_text()
    task = robots.load("panda")
    from torch_manifold import ChainTask

    from_text = ChainTask.from_urdf(text, end_link="panda_link8")
    with pytest.raises(CollisionError, match="urdf="):
        CollisionModel.from_task(from_text)
    assert CollisionModel.from_task(from_text, urdf=text).num_spheres == CollisionModel.from_task(task).num_spheres


@pytest.mark.parametrize("engine", ["numpy", "numba"])
def test_plain_float64_queries_take_the_numpy_frames_and_equal_the_torch_path(model, monkeypatch, engine):
    """Clearances, distances and centres of plain CPU float64 configurations come from the numpy twin of the chain
    (or its compiled twin, with numba); they equal the torch path's, and gradients (q with grad) still flow through
    torch."""
    q = _configs(300, seed=4)
    assert model._frames_twin.ready()  # checked against the torch chain before the spy
    if engine == "numba" and model._frames_twin.compiled is None:
        pytest.skip("numba (the [fast] extra) is not installed")
    if engine == "numpy":
        monkeypatch.setattr(model._frames_twin, "compiled", None)
    twin = model._frames_twin.compiled or model._frames_twin.kinematics
    calls = []
    original = twin.joint_frames
    monkeypatch.setattr(twin, "joint_frames", lambda x: calls.append(x.shape[0]) or original(x))
    fast = (model(q, smooth=None), model(q, smooth=0.01), model.sphere_centres(q), model.distances(q).world)
    expected = [300] * (3 if engine == "numba" else 4)  # with numba the smooth query's loop has its own frames
    assert calls == expected
    monkeypatch.setattr(model, "_frames_twin", None)  # the torch path alone
    reference = (model(q, smooth=None), model(q, smooth=0.01), model.sphere_centres(q), model.distances(q).world)
    for a, b in zip(fast, reference):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    qg = q[:5].clone().requires_grad_(True)
    model(qg, smooth=0.01).sum().backward()
    assert qg.grad is not None and bool(torch.isfinite(qg.grad).all()) and calls == expected


def test_a_chain_rounded_by_a_float32_round_trip_keeps_the_torch_frames():
    rounded = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.5, 0.0, 0.5], 0.1)]).float().double()
    assert not rounded._frames_twin.ready()
    fresh = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.5, 0.0, 0.5], 0.1)])
    assert fresh._frames_twin.ready()
    torch.testing.assert_close(rounded(_configs(20)), fresh(_configs(20)), atol=1e-6, rtol=0)
