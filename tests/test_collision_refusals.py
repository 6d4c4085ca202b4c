"""The collision surface's census items (issue 27 item 6): each refused with a CollisionError naming it, or answered
right. Held joints out of their limits or NaN, a non-finite margin, a half-precision model, an empty point cloud,
and the memory of a query against a large point cloud (bounded by the chunk, not the batch).

References: the joint limits come from the URDF through yourdfpy; clearances against a cloud from a brute-force
``torch.cdist`` over the model's sphere centres and radii.
"""
from __future__ import annotations

import os

import pytest
import torch
import yourdfpy

from torch_manifold import robots
from torch_manifold.collision import Box, CollisionError, CollisionModel, PointCloud, Sphere
from torch_manifold.collision import model as model_module

PANDA_URDF = robots.urdf_path("panda")
FINGER = "panda_finger_joint1"
WORLD = [Sphere([0.45, 0.1, 0.5], 0.12), Box([0.5, -0.3, 0.2], [0.1, 0.1, 0.1])]


def _configs(B: int, seed: int = 0) -> torch.Tensor:
    task = robots.load("panda")
    g = torch.Generator().manual_seed(seed)
    return task.lower + (task.upper - task.lower) * torch.rand(B, 7, generator=g, dtype=torch.float64)


@pytest.fixture(scope="module")
def panda():
    return robots.load("panda")


@pytest.fixture(scope="module")
def world(panda):
    return CollisionModel.from_task(panda, obstacles=WORLD, narrow_phase=False)


def _finger_limits() -> tuple[float, float]:
    lim = yourdfpy.URDF.load(str(PANDA_URDF), load_meshes=False, build_scene_graph=False).joint_map[FINGER].limit
    return float(lim.lower), float(lim.upper)


@pytest.mark.parametrize("value, match", [
    ("above", r"outside the joint's limits \[0.0, 0.04\]"), ("below", "outside the joint's limits"),
    (float("nan"), "must be finite"), (float("inf"), "must be finite"), ("wide", "must be a number"),
])
def test_held_joints_out_of_their_limits_or_not_finite_are_refused(panda, value, match):
    lo, hi = _finger_limits()
    value = {"above": hi + 1e-3, "below": lo - 1e-3}.get(value, value) if isinstance(value, str) else value
    with pytest.raises(CollisionError, match=match) as err:
        CollisionModel.from_task(panda, joint_values={FINGER: value}, narrow_phase=False)
    assert FINGER in str(err.value)


def test_held_joints_inside_their_limits_are_held_there(panda):
    lo, hi = _finger_limits()
    for v in (lo, hi, 0.5 * (lo + hi)):
        m = CollisionModel.from_task(panda, joint_values={FINGER: v}, narrow_phase=False)
        assert m.held_joints[FINGER] == v
        assert m.held_joints["panda_finger_joint2"] == v  # its mimic follows the value given


@pytest.mark.parametrize("margin", [float("nan"), float("inf"), -float("inf"), "0.1 m", None])
def test_a_margin_that_is_not_a_finite_number_is_refused(world, margin):
    q = _configs(4)
    for call in (lambda: world.is_free(q, margin), lambda: world.free_fn(margin),
                 lambda: world.decide_free(q, world(q), margin)):
        with pytest.raises(CollisionError, match="margin must be a finite number"):
            call()


def test_finite_margins_answer_by_the_clearance(world):
    q = _configs(64, seed=1)
    d = world(q)
    for margin in (-0.05, 0.0, 0.02):
        assert torch.equal(world.is_free(q, margin), d > margin)
        assert torch.equal(world.free_fn(margin)(q), d > margin)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_a_half_precision_model_is_refused_with_its_reason(panda, dtype):
    q = _configs(3)
    m = CollisionModel.from_task(panda, obstacles=WORLD, narrow_phase=False).to(dtype)
    for call in (lambda: m(q), lambda: m.is_free(q), lambda: m.distances(q), lambda: m(q, smooth=0.01),
                 lambda: m.link_poses(q), lambda: m.smooth_distance_and_gradient(q, 0.01)):
        with pytest.raises(CollisionError, match=f"{dtype}.*refused"):
            call()
    with pytest.raises(CollisionError, match="refused"):
        CollisionModel.from_urdf(PANDA_URDF, "panda_link8", dtype=dtype, narrow_phase=False)
    back = m.double()
    ref = CollisionModel.from_task(panda, obstacles=WORLD, narrow_phase=False)
    assert torch.allclose(back(q), ref(q), atol=1e-2)  # the half round trip rounded the buffers, nothing else


def test_an_empty_point_cloud_is_no_obstacle(panda, world):
    for points in (torch.zeros(0, 3), []):
        cloud = PointCloud(points, 0.02)
        assert cloud.points.shape == (0, 3) and "0 points" in repr(cloud)
        assert torch.isinf(cloud.sdf(torch.zeros(5, 3))).all()
    q = _configs(16, seed=2)
    with_empty = CollisionModel.from_task(panda, obstacles=[PointCloud([], 0.02), *WORLD], narrow_phase=False)
    assert torch.equal(with_empty(q), world(q))
    d = with_empty.distances(q)
    assert bool((d.world_obstacle >= 1).all())  # the closest obstacle is never the empty cloud
    alone = CollisionModel.from_task(panda, obstacles=[PointCloud([], 0.02)], self_collision=False,
                                     narrow_phase=False)
    assert torch.isinf(alone(q)).all() and alone.is_free(q).all()
    with pytest.raises(CollisionError, match=r"must have shape \(N, 3\), got \(5, 2\)"):
        PointCloud(torch.zeros(5, 2), 0.02)
    with pytest.raises(CollisionError, match=r"must have shape \(N, 3\), got \(0, 4\)"):
        PointCloud(torch.zeros(0, 4), 0.02)


def _peak_rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024


def _reset_peak() -> float:
    """Reset the kernel's peak-RSS mark of this process; the current RSS in MB."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return _peak_rss_mb()


@pytest.mark.skipif(not os.access("/proc/self/clear_refs", os.W_OK), reason="needs Linux's peak-RSS reset")
def test_a_large_point_cloud_query_is_bounded_by_the_chunk_not_the_batch(panda):
    """2e4 points x 128 configurations: one chunk of the whole batch held (points x spheres x 3 x rows) float64
    entries, over 1 GB; the chunk is capped at CHUNK_ELEMENTS pair distances, so the peak stays far below."""
    g = torch.Generator().manual_seed(3)
    pts = torch.rand(20000, 3, generator=g, dtype=torch.float64) * torch.tensor([1.2, 1.2, 0.6]) \
        + torch.tensor([-0.6, -0.6, 0.9])  # a slab over the arm
    cloud = PointCloud(pts, 0.01)
    m = CollisionModel.from_task(panda, obstacles=[cloud], self_collision=False, narrow_phase=False)
    q = _configs(128, seed=4)
    rows = m._rows_per_chunk()
    assert rows * len(pts) * m.num_spheres <= model_module.CHUNK_ELEMENTS and rows >= 1
    unbounded_mb = len(pts) * m.num_spheres * len(q) * 3 * 8 / 2**20
    m(q[:2])
    start = _reset_peak()
    d = m(q)
    grown = _peak_rss_mb() - start
    print(f"peak grew {grown:.0f} MB (one chunk of the whole batch: {unbounded_mb:.0f} MB)")
    assert grown < 0.2 * unbounded_mb, (grown, unbounded_mb)
    centres = m.sphere_centres(q[::32])  # (b, S, 3): a brute-force reference on a few rows
    ref = (torch.cdist(centres, pts) - cloud.radius - m.radii[:, None]).amin((1, 2))
    assert torch.allclose(d[::32], ref, atol=1e-9)
    assert torch.equal(m.is_free(q, 0.0), d > 0.0)


_SMOOTH_GRADIENT_PEAK = """
import sys, torch
from torch_manifold import robots
from torch_manifold.collision import CollisionModel, PointCloud
from torch_manifold.collision import model as model_module
model_module.CHUNK_ELEMENTS = 1 << 18  # two configurations a chunk at this cloud's size
g = torch.Generator().manual_seed(5)
pts = torch.rand(6000, 3, generator=g, dtype=torch.float64) * torch.tensor([1.2, 1.2, 0.6]) \\
    + torch.tensor([-0.6, -0.6, 0.9])
task = robots.load("panda")
m = CollisionModel.from_task(task, obstacles=[PointCloud(pts, 0.01)], self_collision=False,
                             narrow_phase=False).float()
q = (task.lower + (task.upper - task.lower) * torch.rand(16, 7, generator=g, dtype=torch.float64)).float()
def peak():
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024
m.smooth_distance_and_gradient(q[:2], 0.01)
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
start = peak()
if sys.argv[1] == "chunked":
    m.smooth_distance_and_gradient(q, 0.01)
else:
    x = q.clone().requires_grad_(True)
    torch.autograd.grad(m(x, smooth=0.01).sum(), x)
print(peak() - start)
"""


def _smooth_gradient_peak_mb(mode: str) -> float:
    """Peak-RSS growth (MB) of one smooth clearance-and-gradient query in a fresh process: a long test process
    reuses the memory it freed earlier, so its peak says little about one call."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _SMOOTH_GRADIENT_PEAK, mode], capture_output=True, text=True,
                         timeout=300, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def test_the_autograd_smooth_gradient_holds_one_chunk_graph_at_a_time(panda, monkeypatch):
    """smooth_distance_and_gradient outside the compiled loop (float32 here) runs one autograd pass per chunk: the
    same values and gradients as one pass over the whole batch, whose graph holds every chunk's pair distances."""
    monkeypatch.setattr(model_module, "CHUNK_ELEMENTS", 1 << 18)  # two configurations a chunk at this cloud's size
    g = torch.Generator().manual_seed(5)
    pts = torch.rand(6000, 3, generator=g, dtype=torch.float64) * torch.tensor([1.2, 1.2, 0.6]) \
        + torch.tensor([-0.6, -0.6, 0.9])
    m = CollisionModel.from_task(panda, obstacles=[PointCloud(pts, 0.01)], self_collision=False,
                                 narrow_phase=False).float()
    q = _configs(16, seed=6).float()
    assert m._rows_per_chunk() <= 2
    c, grad = m.smooth_distance_and_gradient(q, 0.01)
    x = q.clone().requires_grad_(True)
    whole = m(x, smooth=0.01)
    (ref,) = torch.autograd.grad(whole.sum(), x)
    assert torch.allclose(c, whole.detach()) and torch.allclose(grad, ref, atol=1e-5)
    if not os.access("/proc/self/clear_refs", os.W_OK):
        pytest.skip("the memory half needs Linux's peak-RSS reset")
    chunked, one_pass = _smooth_gradient_peak_mb("chunked"), _smooth_gradient_peak_mb("one_pass")
    print(f"peak grew {chunked:.0f} MB chunked, {one_pass:.0f} MB in one pass")
    assert chunked < 0.35 * one_pass, (chunked, one_pass)
