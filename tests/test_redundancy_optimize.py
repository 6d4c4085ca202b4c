"""optimize_on_manifold against closed forms: the planar arm's manipulability maximum (analytic inverse kinematics,
a dense sweep), two components with the better optimum on the second, an optimum at a joint limit, an obstacle over
the unconstrained optimum, a 2-D manifold through the frontier sampler, a family with an unreachable target, a
blocked manifold, and the refusals."""
import math

import pytest
import torch
from test_redundancy_criteria import planar_manipulability

import torch_manifold as tm
from torch_manifold.errors import ManifoldError, ManifoldTypeError
from torch_manifold.redundancy import Manipulability, PostureDistance, optimize_on_manifold
from torch_manifold.robots import PLANAR3_LINK_LENGTHS

TARGET = (0.3, 0.4)


def analytic_manifold(lengths, target, points=200001) -> torch.Tensor:
    """Every configuration of the 3-link arm reaching ``target``, by closed-form IK over the last link's absolute
    angle phi (both elbow branches): (N, 3)."""
    l1, l2, l3 = lengths
    phi = torch.linspace(-math.pi, math.pi, points, dtype=torch.float64)
    wx, wy = target[0] - l3 * torch.cos(phi), target[1] - l3 * torch.sin(phi)
    c2 = (wx ** 2 + wy ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2)
    ok = c2.abs() <= 1
    rows = []
    for sign in (1.0, -1.0):
        q2 = sign * torch.acos(c2[ok])
        q1 = torch.atan2(wy[ok], wx[ok]) - torch.atan2(l2 * torch.sin(q2), l1 + l2 * torch.cos(q2))
        rows.append(torch.stack((q1, q2, phi[ok] - q1 - q2), -1))
    return torch.cat(rows)


def circles(centres, limits=10.0):
    """A 2-joint task whose manifold is unit circles around ``centres`` (one component each)."""
    c = torch.tensor(centres, dtype=torch.float64)

    def fn(q):
        return torch.prod((q[None, :] - c).pow(2).sum(-1) - 1.0, 0, keepdim=True)

    lim = torch.full((2,), limits, dtype=torch.float64)
    return tm.FunctionTask(fn, n=2, m=1, lower=-lim, upper=lim, periodic=torch.zeros(2, dtype=torch.bool))


def first_joint(q):
    return q[:, 0]


def test_planar_arm_manipulability_maximum_is_the_closed_form():
    arm = tm.robots.load("planar3")
    q_ref = analytic_manifold(PLANAR3_LINK_LENGTHS, TARGET)
    best = float(planar_manipulability(q_ref, PLANAR3_LINK_LENGTHS).max())
    opt = optimize_on_manifold(arm, torch.tensor(TARGET, dtype=torch.float64), Manipulability(arm), step=0.2)
    assert bool(opt.success) and opt.reason == ""
    assert abs(float(opt.value) - best) <= 1e-9 * best
    assert float(opt.residual) <= 1e-10
    torch.testing.assert_close(planar_manipulability(opt.q[None], PLANAR3_LINK_LENGTHS)[0], opt.value)
    assert float(opt.value) >= float(opt.component_value.max()) - 1e-15


def test_two_components_better_optimum_on_the_second():
    task = circles([(0.0, 0.0), (3.0, 0.0)])
    q0 = torch.tensor([[0.9, 0.1]], dtype=torch.float64)  # the first component traced is the circle at the origin
    opt = optimize_on_manifold(task, torch.zeros(1, dtype=torch.float64), first_joint, step=0.1,
                               sample_options=dict(q0=q0, n_guesses=1))
    assert opt.component_q.shape[0] == 2
    assert float(opt.component_value[0]) == pytest.approx(1.0, abs=1e-9)  # max of q1 on the first circle
    assert float(opt.component_value[1]) == pytest.approx(4.0, abs=1e-9)  # ... and on the second
    torch.testing.assert_close(opt.q, torch.tensor([4.0, 0.0], dtype=torch.float64), atol=1e-4, rtol=0)
    assert bool(opt.success)


def test_optimum_at_a_joint_limit():
    task = circles([(0.0, 0.0)])
    task.upper[0] = 0.5  # the circle's part with q1 > 0.5 is outside the limits
    opt = optimize_on_manifold(task, torch.zeros(1, dtype=torch.float64), first_joint, step=0.1)
    assert bool(opt.success)
    assert float(opt.value) == pytest.approx(0.5, abs=1e-8)
    assert float(opt.q[0]) <= 0.5 and abs(abs(float(opt.q[1])) - math.sqrt(0.75)) <= 1e-6
    assert opt.iterations <= 5  # the step that meets the limit lands on it (no creeping up to it)


def test_obstacle_over_the_unconstrained_optimum_moves_it_and_keeps_it_free():
    task = circles([(0.0, 0.0)])
    centre, radius = torch.tensor([1.0, 0.0], dtype=torch.float64), 0.3

    def clearance(q):  # a disc obstacle in joint space, signed distance
        return (q - centre).norm(dim=-1) - radius

    free_opt = optimize_on_manifold(task, torch.zeros(1, dtype=torch.float64), first_joint, step=0.1)
    opt = optimize_on_manifold(task, torch.zeros(1, dtype=torch.float64), first_joint, step=0.1, collision=clearance)
    assert float(free_opt.value) == pytest.approx(1.0, abs=1e-9)
    expected = 1.0 - radius ** 2 / 2  # on the circle, |q - (1, 0)|^2 = 2 - 2 cos(theta) = radius^2
    assert bool(opt.success) and float(clearance(opt.q[None])[0]) > 0
    assert float(opt.value) == pytest.approx(expected, abs=1e-5)
    assert float(opt.value) <= expected + 1e-9  # the residual (1e-10) allows a hair past the boundary value
    assert opt.iterations <= 12  # steps aimed at the boundary the clearances interpolate (halving took 28)


def test_a_blocked_lower_maximum_stops_early():
    """cos(2 theta) + 0.1 cos(theta) on the unit circle: maxima 1.1 at theta = 0 and 0.9 at theta = pi, the second
    behind an obstacle. Its row cannot catch up with the first and stops instead of creeping to the obstacle."""
    task = circles([(0.0, 0.0)])
    centre, radius = torch.tensor([-1.0, 0.0], dtype=torch.float64), 0.3

    def criterion(q):
        return q[:, 0] ** 2 - q[:, 1] ** 2 + 0.1 * q[:, 0]

    opt = optimize_on_manifold(task, torch.zeros(1, dtype=torch.float64), criterion, step=0.1,
                               collision=lambda q: (q - centre).norm(dim=-1) - radius)
    assert float(opt.value) == pytest.approx(1.1, abs=1e-8) and bool(opt.success)
    assert int(opt.n_candidates) >= 2 and opt.iterations <= 4  # 11 when the blocked row creeps on


def test_two_dimensional_manifold_through_the_frontier():
    lim = torch.full((3,), 2.0, dtype=torch.float64)
    plane = tm.FunctionTask(lambda q: q.sum(-1, keepdim=True), n=3, m=1, lower=-lim, upper=lim,
                            periodic=torch.zeros(3, dtype=torch.bool))
    s, q_ref = 1.0, torch.tensor([1.5, -0.5, 2.0], dtype=torch.float64)
    opt = optimize_on_manifold(plane, torch.tensor([s], dtype=torch.float64), PostureDistance(q_ref), step=0.5)
    closest = q_ref - (q_ref.sum() - s) / 3  # the foot of the perpendicular on the plane
    assert bool(opt.success)
    torch.testing.assert_close(opt.q, closest, atol=1e-5, rtol=0)
    assert float(opt.value) == pytest.approx(-abs(float(q_ref.sum()) - s) / math.sqrt(3), abs=1e-8)


def test_family_with_an_unreachable_target_fails_that_target_alone():
    arm = tm.robots.load("planar3")
    targets = torch.tensor([[0.3, 0.4], [5.0, 0.0], [0.2, 0.3]], dtype=torch.float64)
    c = Manipulability(arm)
    with pytest.warns(tm.errors.ManifoldWarning, match="unreachable"):
        fam = optimize_on_manifold(arm, targets, c, step=0.2)
    assert fam.success.tolist() == [True, False, True]
    assert fam.reason[1].startswith("unreachable") and fam.reason[0] == fam.reason[2] == ""
    assert fam.q.shape == (3, 3) and bool(torch.isnan(fam.q[1]).all())
    for t in (0, 2):
        one = optimize_on_manifold(arm, targets[t], c, step=0.2)
        assert float(fam.value[t]) == pytest.approx(float(one.value), rel=1e-9)
        assert fam.for_target(t).q.shape == (3,)


def test_single_unreachable_and_blocked_targets_fail_with_the_reason():
    arm = tm.robots.load("planar3")
    far = optimize_on_manifold(arm, torch.tensor([5.0, 0.0], dtype=torch.float64), Manipulability(arm))
    assert not bool(far.success) and far.reason.startswith("unreachable")
    blocked = optimize_on_manifold(arm, torch.tensor(TARGET, dtype=torch.float64), Manipulability(arm),
                                   collision=lambda q: torch.zeros(q.shape[0], dtype=torch.bool))
    assert not bool(blocked.success) and blocked.reason.startswith("blocked")


def test_bad_input_raises_manifold_errors_naming_it():
    arm = tm.robots.load("planar3")
    target = torch.tensor(TARGET, dtype=torch.float64)
    with pytest.raises(ManifoldError, match=r"to shape \(\d+,\), got \(\d+, 1\)"):
        optimize_on_manifold(arm, target, lambda q: q[:, :1])
    with pytest.raises(ManifoldError, match="NaN or inf"):
        optimize_on_manifold(arm, target, lambda q: q[:, 0] / 0.0 * 0.0)
    samples = tm.sample_manifold(arm, target, step=0.3)
    with pytest.raises(ManifoldError, match="samples is empty"):
        optimize_on_manifold(arm, target, Manipulability(arm), samples=samples.select(samples.q[:, 0] > 99))
    with pytest.raises(ManifoldError, match="other targets"):
        optimize_on_manifold(arm, torch.tensor([0.2, 0.3], dtype=torch.float64), Manipulability(arm), samples=samples)
    with pytest.raises(ManifoldTypeError, match="criterion must be callable"):
        optimize_on_manifold(arm, target, "manipulability")
    with pytest.raises(ManifoldError, match="target"):
        optimize_on_manifold(arm, torch.tensor([0.3, torch.nan], dtype=torch.float64), Manipulability(arm))


def test_given_samples_are_used_as_they_are():
    arm = tm.robots.load("planar3")
    target = torch.tensor(TARGET, dtype=torch.float64)
    samples = tm.sample_manifold(arm, target, step=0.2, seed=3)
    opt = optimize_on_manifold(arm, target, Manipulability(arm), samples=samples)
    assert opt.samples is samples and int(opt.n_samples) == len(samples)
    assert bool(opt.success)


def test_local_maxima_of_each_component():
    """Samples on two circles (two groups) with value cos(3 theta) (first) and cos(theta) (second): the three and one
    maxima, best first, and nothing from excluded (-inf) samples."""
    from torch_manifold.redundancy.candidates import local_maxima
    from torch_manifold.space import JointSpace

    theta = torch.arange(60, dtype=torch.float64) * (2 * math.pi / 60)
    ring = torch.stack((torch.cos(theta), torch.sin(theta)), -1)
    q = torch.cat((ring, ring + 5.0))
    value = torch.cat((torch.cos(3 * theta) + 0.01 * theta, torch.cos(theta)))
    group = torch.cat((torch.zeros(60, dtype=torch.long), torch.ones(60, dtype=torch.long)))
    space = JointSpace(torch.zeros(2, dtype=torch.bool))
    idx, grp = local_maxima(q, value, group, space, radius=0.16, per_group=5)
    assert idx.tolist() == [40, 20, 59, 60] and grp.tolist() == [0, 0, 0, 1]  # the tilt lifts 59 over 0
    value[40] = -math.inf  # excluded: its neighbours become the maxima there
    idx, _ = local_maxima(q, value, group, space, radius=0.16, per_group=3)
    assert idx.tolist() == [20, 59, 41, 60]


def test_success_is_checked_at_the_returned_row():
    """Samples marked free by a stale checker: the optimiser's own collision test decides, and a row it calls
    blocked is no success."""
    arm = tm.robots.load("planar3")
    target = torch.tensor(TARGET, dtype=torch.float64)
    samples = tm.sample_manifold(arm, target, step=0.2, seed=0)
    samples.free = torch.ones(len(samples), dtype=torch.bool)
    opt = optimize_on_manifold(arm, target, Manipulability(arm), samples=samples,
                               collision=lambda q: torch.zeros(q.shape[0], dtype=torch.bool))
    assert not bool(opt.success) and opt.reason.startswith("not refined")
