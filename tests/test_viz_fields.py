"""Field grids and field pictures on a GP fitted to the exact planar-arm manifold."""
import math

import pytest
import torch

from torch_manifold.gp import ManifoldGP
from torch_manifold.viz import draw_paths, field_grid, plot_distance_field, plot_level_set, plot_manifold_fields

from _viz_ground_truth import TARGET, planar_manifold


@pytest.fixture(scope="module")
def fitted():
    task, q = planar_manifold(points=120)
    return task, q, ManifoldGP.fit(q[::3], lengthscale=0.5)  # fixed: the test reads level-set widths


def test_full_grid_equals_direct_evaluation(fitted):
    _, _, gp = fitted
    grid = field_grid(gp, (0, 1, 2), resolution=7)
    direct = gp(grid.points.to(torch.float64))
    assert torch.allclose(grid.phi.reshape(-1), direct, atol=1e-12)
    assert torch.allclose(grid.distance.reshape(-1), gp.distance(grid.points), atol=1e-12)


def test_max_marginal_bounds_every_slice_and_does_not_depend_on_chunking(fitted):
    _, q, gp = fitted
    cands = q[::5]
    marg = field_grid(gp, (0, 2), resolution=15, others=cands)
    small = field_grid(gp, (0, 2), resolution=15, others=cands, chunk=37)
    # equal up to round-off: a chunk's matrix products may block differently in BLAS
    torch.testing.assert_close(marg.phi, small.phi, rtol=1e-12, atol=1e-14)
    for c in cands[:4]:
        sl = field_grid(gp, (0, 2), resolution=15, fixed=c)
        assert bool((marg.phi >= sl.phi - 1e-12).all())
        assert bool((marg.distance <= sl.distance + 1e-12).all())


def test_level_set_points_lie_on_the_true_manifold(fitted):
    task, _, gp = fitted
    grid = field_grid(gp, (0, 1, 2), resolution=48)
    inside = grid.points[grid.phi.reshape(-1) > 0.99]
    assert inside.shape[0] >= 20
    err = (task(inside) - torch.tensor(TARGET, dtype=torch.float64)).norm(dim=-1)
    # grid spacing is 2 pi / 47 ~ 0.13 rad: points pass only within a fraction of it
    assert float(err.max()) < 0.25
    fig = plot_level_set(grid, threshold=0.99)
    assert sum(len(c.get_offsets()) for c in fig.axes[0].collections) == inside.shape[0]


def test_level_set_refuses_an_empty_picture(fitted):
    _, _, gp = fitted
    with pytest.raises(ValueError, match="no grid point"):
        plot_level_set(gp, resolution=5, threshold=1.5)


def test_other_joints_must_be_specified(fitted):
    _, _, gp = fitted
    with pytest.raises(ValueError, match="other joints"):
        field_grid(gp, (0, 1), resolution=5)
    with pytest.raises(ValueError, match="resolution"):
        field_grid(gp, (0, 1, 2), resolution=1)
    with pytest.raises(ValueError, match="limits"):
        field_grid(gp, (0, 1, 2), resolution=4, limits=[(-1, 1)])


def test_three_panel_figure_and_paths(fitted, tmp_path):
    _, q, gp = fitted
    start = torch.zeros(2, 3, dtype=torch.float64)
    paths = torch.stack([torch.stack([s + (q[0] - s) * t for t in torch.linspace(0, 1, 5)]) for s in start])
    fig = plot_manifold_fields(gp, resolution=24, threshold=0.98, samples=q[::3], paths=paths,
                               save=tmp_path / "fields.png")
    assert len([a for a in fig.axes if a.name == "3d"]) == 3
    assert (tmp_path / "fields.png").stat().st_size > 10_000
    red = [l for l in fig.axes[0].lines if l.get_color() == "red"]
    assert len(red) == 2
    fig2 = plot_distance_field(gp, (0, 1), fixed=q[0], resolution=20, paths=paths)
    assert fig2.axes[0].name != "3d"


def test_draw_paths_rejects_bad_shapes(fitted):
    fig = plot_distance_field(fitted[2], (0, 1), fixed=fitted[1][0], resolution=6)
    with pytest.raises(ValueError, match="paths"):
        draw_paths(fig.axes[0], torch.zeros(2, 2, 2, 3), (0, 1))
