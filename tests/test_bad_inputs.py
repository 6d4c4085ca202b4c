"""Bad-input census: every call below must give the library's own clear error or warning (table-driven).

Each row is one call a new user could make by mistake. A row passes only when the call raises the
library's own exception class (a :class:`~torch_manifold.errors.ManifoldError`, which is a ``ValueError``)
whose message matches the row's pattern, or warns a :class:`~torch_manifold.errors.ManifoldWarning`, or
(for the rows that must succeed on unusual but valid input) returns a result the row checks. A raw torch
error, a NaN or a silent wrong answer fails the row.
"""
from __future__ import annotations

import math

import pytest
import torch

import torch_manifold as tm
from torch_manifold.collision import Box, Capsule, CollisionModel, PointCloud, Sphere
from torch_manifold.errors import ManifoldError, ManifoldWarning, NotFittedError

ARM = tm.PlanarArm((0.3, 0.25, 0.2))
T2 = torch.tensor([0.3, 0.4], dtype=torch.float64)
F64 = torch.float64


def _panda():
    return tm.robots.load("panda", kind="pose")


def _gp():
    return tm.ManifoldGP.fit(tm.sample_manifold(ARM, T2, step=0.5, seed=0))


RAISES = [
    # task maps
    ("planar: q with the wrong number of joints", lambda: ARM(torch.zeros(4, 2)), "columns"),
    ("planar: q of rank 3", lambda: ARM(torch.zeros(2, 2, 3)), "shape"),
    ("planar: NaN q", lambda: ARM(torch.tensor([0.0, float("nan"), 0.0])), "NaN"),
    ("planar: q not a tensor", lambda: ARM([0.0, 0.0, 0.0]), "torch.Tensor"),
    ("planar: target of the wrong size", lambda: ARM.residual(torch.zeros(3), torch.zeros(3)), "target"),
    ("planar: NaN target", lambda: ARM.residual(torch.zeros(3), torch.tensor([float("nan"), 0.0])), "NaN"),
    ("planar: negative link length", lambda: tm.PlanarArm((0.3, -0.1)), "positive"),
    ("planar: unknown component", lambda: tm.PlanarArm((0.3, 0.2), components=("z",)), "components"),
    ("task: inverted limits", lambda: tm.PlanarArm((0.3, 0.2), lower=torch.tensor([1.0, 0.0]),
                                                   upper=torch.tensor([0.0, 1.0])), "lower < upper"),
    ("panda: unknown end link", lambda: tm.robots.load("panda", end_link="panda_link99"), "panda_link99"),
    ("panda: unknown kind", lambda: tm.robots.load("panda", kind="velocity"), "kind"),
    ("panda: reflection as a pose_target rotation",
     lambda: _panda().pose_target(torch.zeros(3), torch.diag(torch.tensor([1.0, 1.0, -1.0]))), "rotation"),
    ("panda: zero quaternion target", lambda: _panda().check_target(torch.zeros(7)), "nonzero"),
    ("panda: non-homogeneous 4x4 target", lambda: _panda().check_target(torch.ones(1, 4, 4)), "homogeneous"),
    ("urdf: missing file", lambda: tm.ChainTask.from_urdf("/no/such/robot.urdf", end_link="a"), "not found"),
    ("urdf: malformed xml", lambda: tm.ChainTask.from_urdf("<robot><link name='a'>", end_link="a"), "malformed"),
    ("robots: unknown robot", lambda: tm.robots.load("atlas"), "unknown robot"),
    ("function task: fn not callable", lambda: tm.FunctionTask(3, n=3, m=1), "callable"),
    # sampling
    ("sample: step <= 0", lambda: tm.sample_manifold(ARM, T2, step=0.0), "step"),
    ("sample: NaN step", lambda: tm.sample_manifold(ARM, T2, step=float("nan")), "step"),
    ("sample: unknown method", lambda: tm.sample_manifold(ARM, T2, method="rrt"), "method"),
    ("sample: no redundancy", lambda: tm.sample_manifold(tm.PlanarArm((0.3, 0.2)), T2), "redundancy"),
    ("sample: unreachable target", lambda: tm.sample_manifold(ARM, torch.tensor([2.0, 0.0]), init_iter=20),
     "unreachable"),
    ("sample: empty family", lambda: tm.sample_manifold(ARM, torch.zeros(0, 2)), "no rows"),
    ("sample: q0 with the wrong width", lambda: tm.sample_manifold(ARM, T2, q0=torch.zeros(2, 2)), "q0"),
    ("sample: zigzag gain >= 2", lambda: tm.sample_manifold(ARM, T2, method="zigzag", gamma=2.5), "gamma"),
    ("sample: tol <= 0", lambda: tm.sample_manifold(ARM, T2, tol=-1.0), "tol"),
    ("refine: tol not a number", lambda: tm.projection.refine_to_task(ARM, T2, torch.zeros(3, dtype=F64), tol="small"),
     "tol must be a finite positive number, got str"),
    ("sample: max_steps 0", lambda: tm.sample_manifold(ARM, T2, max_steps=0), "max_steps"),
    ("sample: unknown backend", lambda: tm.sample_manifold(ARM, T2, backend="jax"), "backend"),
    ("sample: on_budget typo", lambda: tm.sample_manifold(ARM, T2, on_budget="warning"), "on_budget"),
    ("sample: periodic mask of the wrong size", lambda: tm.sample_manifold(ARM, T2, periodic=torch.ones(2)),
     "periodic"),
    ("sample: dedup out of range", lambda: tm.sample_manifold(ARM, T2, dedup=3.0), "dedup"),
    ("sample: not a task", lambda: tm.sample_manifold("panda", T2), "TaskMap"),
    ("sample: a collision checker that is not callable", lambda: tm.sample_manifold(ARM, T2, collision=3),
     "collision"),
    ("random ik: n_samples 0", lambda: tm.random_ik_samples(ARM, T2, 0), "n_samples"),
    ("random ik: empty family", lambda: tm.random_ik_samples(ARM, torch.zeros(0, 2), 3), "no rows"),
    ("solve_ik: max_step <= 0", lambda: tm.solve_ik(ARM, T2, torch.zeros(3), max_step=0.0), "max_step"),
    ("solve_ik: NaN guesses", lambda: tm.solve_ik(ARM, T2, torch.full((2, 3), float("nan"))), "NaN"),
    ("coverage: samples of rank 1", lambda: tm.coverage_volume(torch.zeros(3)), "(N, n)"),
    # implicit model
    ("gp: empty samples", lambda: tm.ManifoldGP.fit(torch.zeros(0, 3)), "empty"),
    ("gp: NaN samples", lambda: tm.ManifoldGP.fit(torch.full((4, 3), float("nan"))), "NaN"),
    ("gp: lengthscale <= 0", lambda: tm.ManifoldGP.fit(torch.zeros(4, 3), lengthscale=0.0), "lengthscale"),
    ("gp: noise < 0", lambda: tm.ManifoldGP.fit(torch.zeros(4, 3), noise=-1.0), "noise"),
    ("gp: unknown method", lambda: tm.ManifoldGP.fit(torch.zeros(4, 3), method="svgp"), "method"),
    ("gp: unknown distance", lambda: tm.ManifoldGP.fit(torch.zeros(4, 3), distance="euclid"), "distance"),
    ("gp: query of the wrong width", lambda: _gp().query(torch.zeros(2, 5)), "columns"),
    ("gp: NaN query", lambda: _gp().query(torch.full((2, 3), float("nan"))), "NaN"),
    ("gp: not a tensor to fit", lambda: tm.ManifoldGP.fit("samples"), "tensor"),
    # queries
    ("project: unfitted field", lambda: tm.project(tm.ManifoldGP(3), torch.zeros(2, 3)), "not fitted"),
    ("project: q of the wrong width", lambda: tm.project(_gp(), torch.zeros(2, 4)), "dimension"),
    ("project: refine without a task", lambda: tm.project(_gp(), torch.zeros(2, 3), refine=True), "task"),
    ("project: unknown method", lambda: tm.project(_gp(), torch.zeros(2, 3), method="newton"), "method"),
    ("project: task without target", lambda: tm.project(_gp(), torch.zeros(2, 3), task=ARM), "together"),
    ("solutions: n_solutions 0", lambda: tm.manifold_solutions(_gp(), 0), "n_solutions"),
    ("path: step_size <= 0", lambda: tm.path_to_manifold(_gp(), torch.zeros(2, 3), step_size=0.0), "step_size"),
    ("cost: trajectory of rank 1", lambda: tm.ManifoldDistanceCost(_gp())(torch.zeros(3)), "shape"),
    ("cost: unknown waypoints", lambda: tm.ManifoldDistanceCost(_gp(), waypoints="some"), "waypoints"),
    ("field: object without query", lambda: tm.project(object(), torch.zeros(2, 3)), "query"),
    # collision
    ("collision: negative sphere radius", lambda: Sphere([0.0, 0.0, 0.0], -0.1), "radius"),
    ("collision: NaN sphere centre", lambda: Sphere([float("nan"), 0.0, 0.0], 0.1), "NaN"),
    ("collision: box centre of the wrong size", lambda: Box([0.0, 0.0], [0.1, 0.1, 0.1]), "center"),
    ("collision: box with a reflection", lambda: Box([0.0] * 3, [0.1] * 3, rotation=torch.diag(torch.tensor(
        [1.0, 1.0, -1.0]))), "rotation"),
    ("collision: capsule with a zero radius", lambda: Capsule([0.0] * 3, [0.0, 0.0, 1.0], 0.0), "radius"),
    ("collision: point cloud of the wrong shape", lambda: PointCloud(torch.zeros(4, 2), 0.01), "points"),
    ("collision: obstacle list with a non-shape", lambda: CollisionModel.from_task(
        _panda(), obstacles=["table"]), "obstacle"),
    ("collision: q of the wrong width", lambda: CollisionModel.from_task(_panda())(torch.zeros(2, 3)), "columns"),
]


@pytest.mark.parametrize("what,call,pattern", RAISES, ids=[r[0] for r in RAISES])
def test_bad_input_gets_the_library_error(what, call, pattern):
    with pytest.raises(ManifoldError) as info:
        call()
    assert pattern.lower() in str(info.value).lower(), f"{what}: message {info.value!r} does not name {pattern!r}"


WARNS = [
    ("sample: tol below float64 resolution", lambda: tm.sample_manifold(ARM, T2, tol=1e-30, init_iter=5,
                                                                        on_unreachable="skip"), "resolution"),
    ("sample: a step coarse against the loop", lambda: tm.sample_manifold(ARM, T2, step=4.0, seed=0), "coarse"),
    ("sample: budget ends the walk", lambda: tm.sample_manifold(ARM, T2, step=0.1, max_steps=5, seed=0),
     "budget"),
]


@pytest.mark.parametrize("what,call,pattern", WARNS, ids=[w[0] for w in WARNS])
def test_degenerate_runs_warn_with_the_reason(what, call, pattern):
    with pytest.warns(ManifoldWarning, match=pattern):
        try:
            call()
        except ManifoldError:  # the run may also refuse after warning; the warning is what this row checks
            pass


def _empty_results():
    gp = _gp()
    e = torch.zeros(0, 3, dtype=F64)
    return [
        ("gp.query", gp.query(e).distance),
        ("gp.variance", gp.variance(e)),
        ("project", tm.project(gp, e).q),
        ("task forward", ARM(e)),
        ("collision", CollisionModel.from_task(_panda())(torch.zeros(0, 7, dtype=F64))),
    ]


def test_empty_batches_give_empty_results():
    for name, out in _empty_results():
        assert out.shape[0] == 0, name


def test_unusual_but_valid_input_gives_right_answers():
    gp = _gp()
    q = tm.sample_manifold(ARM, T2, step=0.5, seed=0).q[:4]
    # integer input is converted, not refused, in every layer
    qi = torch.zeros(2, 3, dtype=torch.long)
    assert ARM(qi).dtype == F64 and gp.query(qi).phi.dtype == F64
    assert torch.isfinite(tm.project(gp, qi).q).all()
    # half precision queries are computed in float32 and returned in the caller's dtype
    half = gp.query(q.half())
    assert half.phi.dtype == torch.float16 and float((half.phi.float() - gp.query(q).phi).abs().max()) < 1e-2
    # float32 extremes never give NaN
    far = gp.query(torch.full((2, 3), 3e38, dtype=torch.float32))
    assert torch.isfinite(far.distance).all()
    # q and q + 2 pi on a wrapped joint are the same configuration for the field
    shifted = q.clone()
    shifted[:, 0] += 2 * math.pi
    assert torch.allclose(gp.query(shifted).distance, gp.query(q).distance, atol=1e-9)


def test_not_fitted_is_also_a_runtime_error():
    with pytest.raises(RuntimeError):
        tm.ManifoldGP(3).query(torch.zeros(1, 3))
    assert issubclass(NotFittedError, ManifoldError)
