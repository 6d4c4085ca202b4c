"""Joint-space scatters: joint choice, colouring, saved images and argument errors."""
import matplotlib.image as mpimg
import numpy as np
import pytest
import torch

from torch_manifold.viz import pick_joints, plot_samples, plot_sampling_comparison

from _viz_ground_truth import planar_manifold


def _n_points(fig):
    return sum(len(c.get_offsets()) for ax in fig.axes for c in ax.collections if hasattr(c, "get_offsets"))


def test_pick_joints_prefers_the_joints_that_move():
    q = torch.zeros(50, 7, dtype=torch.float64)
    q[:, [1, 4, 6]] = torch.rand(50, 3, dtype=torch.float64) * 4 - 2
    q[:, 0] = 3.1  # constant but near the wrap point: circular spread stays zero
    assert pick_joints(q) == (1, 4, 6)


def test_plot_samples_draws_every_point_and_saves_a_png(tmp_path):
    _, q = planar_manifold(points=60)
    path = tmp_path / "sub" / "samples.png"
    fig = plot_samples(q, color_by=None, save=path)
    assert fig.axes[0].name == "3d"
    assert _n_points(fig) == q.shape[0]
    img = mpimg.imread(path)
    assert img.shape[0] > 100 and float(np.std(img[..., :3])) > 0.01  # not blank


def test_plot_samples_colours_by_a_task_parameter():
    _, q = planar_manifold(points=40)
    fig = plot_samples(q, joints=(0, 2), color_by=q[:, 0])
    assert fig.axes[0].name != "3d"  # two joints give a flat plot
    colours = fig.axes[0].collections[0].get_array()
    assert np.allclose(np.asarray(colours), q[:, 0].numpy())


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(joints=(0, 0, 1)), "distinct"),
        (dict(joints=(0, 1, 5)), "must lie in"),
        (dict(color_by=torch.zeros(3)), "values for"),
        (dict(color_by="colour"), "color_by must be"),
    ],
)
def test_plot_samples_rejects_bad_arguments(kwargs, message):
    _, q = planar_manifold(points=20)
    with pytest.raises(ValueError, match=message):
        plot_samples(q, **kwargs)


def test_plot_samples_rejects_nan_and_wrong_shapes():
    with pytest.raises(ValueError, match="NaN"):
        plot_samples(torch.full((4, 3), float("nan")))
    with pytest.raises(ValueError, match="shape"):
        plot_samples(torch.zeros(3))


def test_sampling_comparison_has_one_panel_per_setting_and_counts_in_the_legend():
    _, q = planar_manifold(points=80)
    fine = {"Newton": q[::2], "Random IK": q[::7]}
    coarse = {"Newton": q[::10]}
    fig = plot_sampling_comparison([fine, coarse], reference=q, titles=["fine", "coarse"])
    assert len(fig.axes) == 2
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert f"Newton (N={q[::2].shape[0]})" in labels
    with pytest.raises(ValueError, match="titles"):
        plot_sampling_comparison([fine, coarse], titles=["one"])


def test_a_3d_plot_refuses_a_flat_axes():
    from matplotlib.figure import Figure

    _, q = planar_manifold(points=20)
    with pytest.raises(ValueError, match="3-D axes"):
        plot_samples(q, ax=Figure().add_subplot())


def test_plots_never_touch_pyplot_or_a_display(tmp_path):
    import os
    import subprocess
    import sys

    code = (
        "import sys, torch\n"
        "from torch_manifold import viz\n"
        "viz.plot_samples(torch.rand(20, 3, dtype=torch.float64), color_by=None, save=sys.argv[1])\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    out = tmp_path / "headless.png"
    done = subprocess.run([sys.executable, "-c", code, str(out)], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 1000
