"""The numpy twins of the collision kernels equal the torch kernels, and the model routes to them only for
plain float64 queries without gradients."""
import numpy as np
import pytest
import torch

from torch_manifold import robots
from torch_manifold.collision import Box, Capsule, CollisionModel, PointCloud, Sphere
from torch_manifold.collision import _kernels as tk
from torch_manifold.collision import _kernels_numpy as nk
from torch_manifold.collision import model as model_module
from torch_manifold.collision.chunks import softmin


def _points(S=9, B=40, seed=0):
    return torch.rand(3, S, B, dtype=torch.float64, generator=torch.Generator().manual_seed(seed)) * 1.2 - 0.6


def _rotation(seed):
    Q = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))[0]
    return torch.tensor(Q if np.linalg.det(Q) > 0 else -Q)


def _same(numpy_out, torch_out):
    (v, r), (tv, tr) = numpy_out, torch_out
    np.testing.assert_allclose(v, tv.numpy(), atol=1e-12, rtol=0)
    np.testing.assert_array_equal(r, tr.numpy())


def _rows_equal(numpy_rows, torch_rows):
    np.testing.assert_allclose(numpy_rows, torch_rows.reshape(numpy_rows.shape).numpy(), atol=1e-12, rtol=0)


def test_each_kernel_equals_its_torch_twin():
    X = _points()
    S, B = X.shape[1:]
    g = torch.Generator().manual_seed(1)
    c = torch.rand(3, 3, dtype=torch.float64, generator=g) - 0.5
    rsum = torch.rand(3, S, dtype=torch.float64, generator=g) * 0.1
    _rows_equal(nk.sphere_rows(X.numpy(), c.numpy(), rsum.numpy()), tk.sphere_rows(X, c, rsum))
    R = torch.stack([_rotation(k) for k in range(2)])
    half = torch.tensor([[0.1, 0.2, 0.05], [0.3, 0.02, 0.1]], dtype=torch.float64)
    rho = torch.rand(S, dtype=torch.float64, generator=g) * 0.05
    box = nk.box_rows(X.numpy(), c[:2].numpy(), R.numpy(), half.numpy(), rho.numpy())
    _rows_equal(box, tk.box_rows(X, c[:2], R, half, rho))
    assert (box < 0).any() and (box > 0).any()  # points inside and outside the boxes
    d = torch.rand(3, 3, dtype=torch.float64, generator=g) - 0.5
    d[1] = 0.0  # a degenerate capsule (a ball)
    _rows_equal(nk.capsule_rows(X.numpy(), c.numpy(), d.numpy(), rsum.numpy()), tk.capsule_rows(X, c, d, rsum))
    i, j = torch.tensor([0, 1, 2, 5]), torch.tensor([3, 4, 8, 6])
    pr = torch.rand(4, dtype=torch.float64, generator=g) * 0.1
    _same(nk.self_min(X.numpy(), i.numpy(), j.numpy(), pr.numpy()), tk.self_min(X, i, j, pr))
    D = torch.randn(30, B, dtype=torch.float64, generator=g)
    for t in (1e-3, 0.01, 1.0):
        np.testing.assert_allclose(nk.softmin(D.numpy(), t), softmin(D, t).numpy(), atol=1e-12, rtol=0)


def test_the_packed_world_min_equals_the_torch_pass(model):
    X = model._centres(_configs(50, seed=4))
    buf = {name: t.numpy() for name, t in model._buffers.items() if t is not None}
    assert all(buf[k].shape[0] for k in ("_ob_sphere_r", "_ob_box_h", "_ob_capsule_r"))  # every kind of element
    _same(nk.closest_world(buf, X.numpy()), tk.closest_world(model._buffers, X))


@pytest.fixture(scope="module")
def model():
    R = _rotation(3)
    cloud = PointCloud(torch.rand(12, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(7)), 0.02)
    world = [Sphere([0.45, 0.1, 0.5], 0.1), Box([0.3, -0.35, 0.35], [0.05, 0.1, 0.05], R),
             Capsule([0.5, 0.35, 0.1], [0.5, 0.3, 0.9], 0.04), cloud]
    return CollisionModel.from_task(robots.load("panda"), obstacles=world)


def _configs(B, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor([-2.9, -1.76, -2.9, -3.07, -2.9, -0.01, -2.9], dtype=torch.float64)
    hi = torch.tensor([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9], dtype=torch.float64)
    return lo + (hi - lo) * torch.rand(B, 7, generator=g, dtype=torch.float64)


def spy(monkeypatch, model, calls):
    original = model._chunk_on_arrays
    monkeypatch.setattr(model, "_chunk_on_arrays",
                        lambda x, smooth, detail: calls.append(x.shape[0]) or original(x, smooth, detail))


def _answers(model, q):
    d = model.distances(q)
    soft = model.distances(q, smooth=0.01)
    return [model(q, smooth=None), d.world, d.self_, d.world_link, d.world_obstacle, d.self_links,
            model(q, smooth=0.01), soft.world, soft.self_, soft.world_link, soft.self_links]


def test_plain_queries_run_on_arrays_and_equal_the_torch_path(model, monkeypatch):
    q = _configs(200, seed=2)
    calls = []
    spy(monkeypatch, model, calls)
    fast = _answers(model, q)
    assert calls == [200] * 4
    monkeypatch.setattr(model_module, "NUMPY_MAX_ROWS", 0)  # the torch kernels alone
    reference = _answers(model, q)
    assert calls == [200] * 4
    assert bool((reference[0] < 0).any()) and bool((reference[0] > 0).any())  # both sides of contact
    for a, b in zip(fast, reference):
        assert a.dtype == b.dtype and a.shape == b.shape
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)


def test_gradients_float32_and_large_batches_stay_on_torch(model, monkeypatch):
    calls = []
    spy(monkeypatch, model, calls)
    for smooth in (None, 0.01):
        qg = _configs(4).requires_grad_(True)
        model(qg, smooth=smooth).sum().backward()
        assert qg.grad is not None and bool(torch.isfinite(qg.grad).all())
    model(_configs(model_module.NUMPY_MAX_ROWS + 1))
    model(_configs(4).float())  # converted to the float64 model's dtype: on arrays
    assert calls == [4]
    single = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.5, 0.0, 0.5], 0.1)]).float()
    spy(monkeypatch, single, calls)
    single(_configs(4).float())
    assert calls == [4]


def test_nothing_to_check_is_infinite_on_arrays():
    bare = CollisionModel.from_task(robots.load("panda"), self_collision=False)
    out = bare.distances(_configs(3))
    assert bool(torch.isinf(out.world).all()) and bool(torch.isinf(out.self_).all())
    assert out.world_link.tolist() == [-1, -1, -1] and out.self_links.tolist() == [[-1, -1]] * 3


def test_new_obstacles_reach_the_arrays_path(monkeypatch):
    model = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.5, 0.0, 0.5], 0.1)])
    q = _configs(20, seed=5)
    before = model(q, smooth=None)
    model.set_obstacles([Box([0.3, 0.2, 0.4], [0.2, 0.2, 0.2]), Sphere([0.0, 0.4, 0.6], 0.15)])
    after = model(q, smooth=None)
    monkeypatch.setattr(model_module, "NUMPY_MAX_ROWS", 0)
    torch.testing.assert_close(after, model(q, smooth=None), atol=1e-12, rtol=0)
    assert not torch.allclose(before, after)
