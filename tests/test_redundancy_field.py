"""ValueField: a criterion's values over manifold samples as a GP field, held to the closed form between samples,
to finite differences for its gradient, and to its own variance at and away from the samples."""
import math

import pytest
import torch
from test_redundancy_criteria import central_difference, planar_manipulability
from test_redundancy_optimize import TARGET, analytic_manifold

import torch_manifold as tm
from torch_manifold.errors import ManifoldError
from torch_manifold.redundancy import ValueField, optimize_on_manifold
from torch_manifold.robots import PLANAR3_LINK_LENGTHS


@pytest.fixture(scope="module")
def fitted():
    arm = tm.robots.load("planar3")
    samples = tm.sample_manifold(arm, torch.tensor(TARGET, dtype=torch.float64), step=0.1, seed=0)
    values = planar_manipulability(samples.q, PLANAR3_LINK_LENGTHS)
    return arm, samples, ValueField.fit(samples, values)


def test_field_matches_the_closed_form_between_samples(fitted):
    _, samples, field = fitted
    between = analytic_manifold(PLANAR3_LINK_LENGTHS, TARGET, points=997)  # closed-form IK, not the samples
    truth = planar_manipulability(between, PLANAR3_LINK_LENGTHS)
    out = field.query(between)
    assert float((out.value - truth).abs().max()) <= 1e-3 * float(truth.abs().max())
    at = field.query(samples.q)
    assert float(at.variance.max()) <= 1e-6 * field.scale
    far = field.query(samples.q[:3] + torch.tensor([0.0, math.pi, 0.0], dtype=torch.float64))
    assert float(far.variance.min()) >= 0.5 * field.scale


def test_field_gradient_matches_finite_differences(fitted):
    _, _, field = fitted
    q = analytic_manifold(PLANAR3_LINK_LENGTHS, TARGET, points=41)[::7] + 0.01
    fd = central_difference(lambda x: field.query(x).value, q, h=1e-6)
    torch.testing.assert_close(field.query(q).gradient, fd, rtol=1e-6, atol=1e-8)


def test_field_as_a_criterion_finds_the_closed_form_maximum(fitted):
    arm, samples, field = fitted
    best = float(planar_manipulability(analytic_manifold(PLANAR3_LINK_LENGTHS, TARGET),
                                       PLANAR3_LINK_LENGTHS).max())
    opt = optimize_on_manifold(arm, torch.tensor(TARGET, dtype=torch.float64), field, samples=samples)
    assert bool(opt.success)
    assert abs(float(planar_manipulability(opt.q[None], PLANAR3_LINK_LENGTHS)[0]) - best) <= 1e-3 * best


def test_field_refuses_bad_values(fitted):
    _, samples, _ = fitted
    with pytest.raises(ManifoldError, match="values"):
        ValueField.fit(samples, torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ManifoldError, match="values contains NaN"):
        ValueField.fit(samples, torch.full((len(samples),), torch.nan, dtype=torch.float64))


def test_field_wraps_periodic_joints():
    """cos(theta) sampled once around a full turn: across the seam at +-pi the field is as good as anywhere."""
    theta = torch.arange(-math.pi, math.pi, 2 * math.pi / 40, dtype=torch.float64)
    field = ValueField.fit(theta[:, None], torch.cos(theta), periodic=True)
    probe = torch.tensor([[math.pi - 0.03], [-math.pi + 0.03], [0.05]], dtype=torch.float64)
    torch.testing.assert_close(field.query(probe).value, torch.cos(probe[:, 0]), rtol=0, atol=1e-4)
