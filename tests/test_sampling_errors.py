"""Bad input to the samplers ends in a clear error."""
import pytest
import torch

from torch_manifold import PlanarArm
from torch_manifold.sampling import coverage_volume, random_ik_samples, sample_manifold, solve_ik

ARM = PlanarArm((0.3, 0.25, 0.2))
GOOD = torch.tensor([0.3, 0.4])


def test_unreachable_target_names_the_best_residual():
    with pytest.raises(ValueError, match=r"unreachable.*best residual 0\.2\d"):
        sample_manifold(ARM, torch.tensor([1.0, 0.0]), init_iter=30, seed=0)  # reach is 0.75: best residual 0.25
    with pytest.raises(ValueError, match="best residual"):
        random_ik_samples(ARM, torch.tensor([1.0, 0.0]), 5, seed=0, max_rounds=2, max_iter=30)


def test_unreachable_in_solve_ik_is_reported_not_raised():
    res = solve_ik(ARM, torch.tensor([1.0, 0.0]), torch.zeros(4, 3) + 0.1, max_iter=50)
    assert not bool(res.converged.any())
    assert torch.allclose(res.residual_norm, torch.full((4,), 0.25, dtype=torch.float64), atol=1e-3)


@pytest.mark.parametrize("step", [0.0, -0.5, float("nan"), float("inf")])
def test_bad_step(step):
    with pytest.raises(ValueError, match="step"):
        sample_manifold(ARM, GOOD, step=step)


def test_bad_targets():
    with pytest.raises(ValueError, match="NaN"):
        sample_manifold(ARM, torch.tensor([float("nan"), 0.1]))
    with pytest.raises(ValueError, match="shape"):
        sample_manifold(ARM, torch.tensor([0.3, 0.4, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        random_ik_samples(ARM, torch.tensor([0.3]), 5)
    with pytest.raises(ValueError, match="NaN"):
        solve_ik(ARM, torch.tensor([0.3, float("inf")]), torch.zeros(3))


def test_bad_seeds():
    with pytest.raises(ValueError, match="q0"):
        sample_manifold(ARM, GOOD, q0=torch.zeros(2))
    with pytest.raises(ValueError, match=r"q0 of guesses per target must have shape \(1, S, 3\)"):
        sample_manifold(ARM, GOOD, q0=torch.zeros(2, 1, 3))  # guesses for 2 targets, 1 target
    with pytest.raises(ValueError, match="q0"):
        sample_manifold(ARM, GOOD, q0=torch.zeros(1, 2, 2))
    with pytest.raises(ValueError, match="q0.*NaN"):
        sample_manifold(ARM, GOOD, q0=torch.full((1, 1, 3), float("nan")))
    with pytest.raises(ValueError, match="q0"):
        sample_manifold(ARM, GOOD, q0=torch.zeros(1, 1, 1, 3))
    with pytest.raises(ValueError, match="q0"):
        solve_ik(ARM, GOOD, torch.zeros(5, 4))
    with pytest.raises(ValueError, match="q0"):
        solve_ik(ARM, GOOD, torch.tensor([0.0, float("nan"), 0.0]))
    with pytest.raises(TypeError, match="q0"):
        solve_ik(ARM, GOOD, [0.0, 0.0, 0.0])


def test_bad_options():
    with pytest.raises(ValueError, match="method"):
        sample_manifold(ARM, GOOD, method="rrt")
    with pytest.raises(ValueError, match="gamma"):
        sample_manifold(ARM, GOOD, method="zigzag", gamma=0.9)
    with pytest.raises(ValueError, match="redundancy"):
        sample_manifold(PlanarArm((0.3, 0.25)), torch.tensor([0.3, 0.1]))
    with pytest.raises(ValueError, match="n_samples"):
        random_ik_samples(ARM, GOOD, 0)
    with pytest.raises(ValueError, match="periodic"):
        sample_manifold(ARM, GOOD, periodic=torch.ones(2, dtype=torch.bool))
    with pytest.raises(TypeError, match="TaskMap"):
        sample_manifold(lambda q: q, GOOD)
    with pytest.raises(ValueError, match="spacing"):
        coverage_volume(torch.zeros(3, 3), spacing=0.0)
    with pytest.raises(ValueError, match=r"\(N, n\)"):
        coverage_volume(torch.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        coverage_volume(torch.full((2, 3), float("nan")))
    with pytest.raises(ValueError, match="coarsen"):
        coverage_volume(torch.zeros(1, 7), spacing=0.05, eps=0.5)


def test_family_with_an_unreachable_target_raises_or_skips():
    family = torch.tensor([[0.3, 0.4], [1.0, 0.0], [0.4, 0.1]])
    with pytest.raises(ValueError, match="target 1 looks unreachable"):
        sample_manifold(ARM, family, step=0.5, init_iter=30, seed=0)
    with pytest.warns(RuntimeWarning, match=r"skipping 1 unreachable targets \[1\]"):
        s = sample_manifold(ARM, family, step=0.5, init_iter=30, on_unreachable="skip", seed=0)
    assert s.settings["unreachable"] == [1]
    assert s.components_per_target.tolist() == [1, 0, 1]
    assert sorted(torch.unique(s.task_index).tolist()) == [0, 2]
    assert float(ARM.residual(s.q, family[s.task_index]).norm(dim=-1).max()) <= 1e-6
    with pytest.raises(ValueError, match="on_unreachable"):
        sample_manifold(ARM, family, on_unreachable="drop")
