"""Collision-aware sampling with plain callables (the CollisionModel tests live in test_collision_*.py)."""
import math

import pytest
import torch
from _sampling_truth import LINKS, wrap

from torch_manifold import PlanarArm
from torch_manifold.errors import CollisionError, ManifoldTypeError
from torch_manifold.sampling import sample_manifold

ARM = PlanarArm(LINKS)
TARGET = torch.tensor([0.3, 0.4], dtype=torch.float64)


def _band(q):
    """'Obstacle' in joint space: the elbow angle inside (0.5, 1.5) rad is blocked."""
    return ~((q[:, 1] > 0.5) & (q[:, 1] < 1.5))


def test_the_walk_goes_through_collisions_and_splits_the_loop_into_free_arcs():
    plain = sample_manifold(ARM, TARGET, step=0.1, seed=0)
    s = sample_manifold(ARM, TARGET, step=0.1, seed=0, collision=_band)
    assert torch.equal(s.q, plain.q)  # geometry never changes the walk
    assert torch.equal(s.free, _band(s.q))
    assert s.clearance is None
    blocked = s.settings["blocked"]
    n_free = int(s.settings["free_components_per_target"][0])
    assert len(blocked) == 2 and n_free == 2  # a closed loop cut twice: two free arcs
    assert bool((s.free_component[~s.free] == -1).all()) and bool((s.free_component[s.free] >= 0).all())
    # every free arc is connected: consecutive samples of an arc (in path order) are one step apart
    for c in range(n_free):
        arc = s.q[s.free_component == c]
        gaps = wrap(arc.diff(dim=0)).norm(dim=-1)
        assert float(gaps.max()) <= 0.16 or int((gaps > 0.16).sum()) == 1  # the loop's seam joins two ends
    # free_samples() keeps exactly the free ones
    assert len(s.free_samples()) == int(s.free.sum())


def test_a_nan_distance_from_the_checker_is_refused_not_counted_as_a_collision():
    nan_elbow = lambda q: torch.where(q[:, 1] > 1.0, math.nan, 1.0).to(q.dtype)  # noqa: E731
    with pytest.raises(CollisionError, match=r"NaN signed distances for \d+ of \d+ configurations"):
        sample_manifold(ARM, TARGET, step=0.1, seed=0, collision=nan_elbow)


@pytest.mark.parametrize("margin", [math.nan, math.inf])
def test_a_margin_that_is_not_a_finite_number_is_refused(margin):
    with pytest.raises(CollisionError, match="collision_margin must be a finite number"):
        sample_manifold(ARM, TARGET, step=0.1, seed=0, collision=lambda q: q[:, 1] - 1.0, collision_margin=margin)


def test_signed_distances_give_clearance_and_a_margin():
    clearance = lambda q: q[:, 1] - 1.0  # noqa: E731  (free where the elbow angle exceeds 1 rad)
    s = sample_manifold(ARM, TARGET, step=0.2, seed=0, collision=clearance, collision_margin=0.25)
    assert torch.allclose(s.clearance, s.q[:, 1] - 1.0)
    assert torch.equal(s.free, s.q[:, 1] - 1.0 > 0.25)


def test_k_dimensional_free_regions_are_graph_components():
    task = PlanarArm(LINKS, components=("x",))
    wall = lambda q: (q[:, 2].abs() > 0.6) & (q[:, 2].abs() < 2.5)  # noqa: E731  (two walls cut q3 into two bands)
    s = sample_manifold(task, torch.tensor([0.05]), step=0.4, seed=0, collision=wall)
    assert s.settings["manifold_dim"] == 2
    labels = s.free_component[s.free]
    assert int(s.settings["free_components_per_target"][0]) == int(labels.max()) + 1 >= 2
    # samples of different free regions are never linked (farther than the link length 1.5 step)
    q = s.q[s.free]
    d = wrap(q[:, None] - q[None]).norm(dim=-1)
    cross = labels[:, None] != labels[None, :]
    assert float(d[cross].min()) >= 1.5 * 0.4 - 1e-9


def test_a_bad_checker_is_refused_clearly():
    with pytest.raises(ManifoldTypeError, match="collision"):
        sample_manifold(ARM, TARGET, step=0.5, seed=0, collision="box")
    with pytest.raises(ManifoldTypeError, match=r"\(B,\) tensor"):
        sample_manifold(ARM, TARGET, step=0.5, seed=0, collision=lambda q: q)


def test_the_field_is_fitted_on_the_free_samples_by_default():
    from torch_manifold import ManifoldGP

    s = sample_manifold(ARM, TARGET, step=0.1, seed=0, collision=_band)
    gp = ManifoldGP.fit(s)
    assert gp.num_samples == int(s.free.sum()) < len(s)
    assert ManifoldGP.fit(s, only_free=False).num_samples == len(s)
    # the blocked stretch is off the field's manifold: its samples are far from the free ones' field
    blocked = s.q[~s.free]
    middle = blocked[len(blocked) // 4: len(blocked) // 4 + 1]
    assert float(gp.distance(middle)) > float(ManifoldGP.fit(s, only_free=False).distance(middle)) + 0.05


def _drake_reference():
    import importlib.util
    import sys
    from pathlib import Path

    if "collision_reference" in sys.modules:
        return sys.modules["collision_reference"]
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "collision_reference.py"
    spec = importlib.util.spec_from_file_location("collision_reference", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["collision_reference"] = module  # dataclasses resolve their module while it executes
    spec.loader.exec_module(module)
    return module


def test_panda_pose_manifold_with_an_obstacle_on_the_elbow_arc():
    from torch_manifold import ChainTask, CollisionModel, ManifoldGP, project, robots
    from torch_manifold.collision import Sphere

    panda = robots.load("panda", kind="pose")
    target = panda(torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64))
    plain = sample_manifold(panda, target, step=0.2, periodic=True, seed=0)
    elbow = ChainTask.from_urdf(robots.urdf_path("panda"), end_link="panda_link4", kind="position")
    centre = elbow(plain.q[len(plain) // 3, : elbow.n])  # the elbow of one sample: that arc is blocked
    world = CollisionModel.from_task(panda, obstacles=[Sphere(centre.tolist(), 0.08)])
    s = sample_manifold(panda, target, step=0.2, periodic=True, seed=0, collision=world)
    assert torch.equal(s.q, plain.q) and 0.3 < float(s.free.double().mean()) < 0.95
    # only free samples carry a free component; every blocked stretch is reported
    assert bool((s.free_component[s.free] >= 0).all()) and bool((s.free_component[~s.free] == -1).all())
    assert len(s.settings["blocked"]) >= 1
    for _, _, first, end in s.settings["blocked"]:
        assert not bool(s.free[first:end].any())
    # an independent reference (Drake's exact geometry) agrees that the free samples touch nothing
    ref = _drake_reference()
    scene = ref.build_scene(world, [Sphere(centre.tolist(), 0.08)])
    assert float(ref.reference_distance(scene, s.q[s.free][::4].numpy()).min()) > 0.0
    # the field is fitted on the free arcs, and its projections refined onto the manifold are free
    gp = ManifoldGP.fit(s)
    assert gp.num_samples == int(s.free.sum())
    starts = s.q[s.free] + 0.05 * torch.randn(int(s.free.sum()), 7, dtype=torch.float64,
                                              generator=torch.Generator().manual_seed(0))
    out = project(gp, starts, max_steps=2, task=panda, target=target, refine=True, collision=world.is_free)
    assert int(out.converged.sum()) > 0.5 * len(starts)
    assert bool(world.is_free(out.q[out.converged]).all())
    assert float(panda.residual(out.q[out.converged], target).norm(dim=-1).max()) <= 1e-8
