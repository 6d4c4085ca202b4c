"""Initial guesses ``q0``: shared by every target ``(S, n)`` or per target ``(T, S, n)``."""
import torch

from torch_manifold import PlanarArm
from torch_manifold.sampling import sample_manifold, solve_ik

ARM = PlanarArm((0.3, 0.25, 0.2))
TARGETS = torch.tensor([[0.3, 0.4], [0.35, 0.35], [0.4, 0.3]], dtype=torch.float64)


def _solutions(guess):
    """One exact solution per target, solved here from ``guess (n,)``."""
    out = []
    for t in TARGETS:
        res = solve_ik(ARM, t, guess[None], tol=1e-12)
        assert bool(res.converged.all())
        out.append(res.q[0])
    return torch.stack(out)


def test_every_target_walks_from_its_own_guess():
    own = _solutions(torch.tensor([0.2, 0.9, 0.4], dtype=torch.float64))[:, None]  # (T, 1, n)
    s = sample_manifold(ARM, TARGETS, step=0.3, seed=0, q0=own)
    starts = s.settings["starts"][:, 0]
    assert torch.allclose(starts, own[:, 0], atol=1e-12)  # already solutions: taken as they are
    for t in range(3):  # and each is one of its target's samples
        assert float((s.q[s.task_index == t] - own[t]).norm(dim=-1).min()) <= 1e-12


def test_shared_guesses_are_tried_for_every_target():
    own = _solutions(torch.tensor([0.2, 0.9, 0.4], dtype=torch.float64))
    s = sample_manifold(ARM, TARGETS, step=0.3, seed=0, q0=own[:1])  # (1, n): target 0's solution for all
    starts = s.settings["starts"][:, 0]
    assert torch.allclose(starts[0], own[0], atol=1e-12)
    assert float((starts[1:] - own[1:]).norm(dim=-1).min()) > 1e-6  # the others solved their own way there


def test_guesses_beyond_the_first_round_are_solved_when_the_first_round_reaches_nothing():
    """The initial search solves its first four guesses, then the rest only for the targets still unreached: four
    given guesses at the circle's centre (zero Jacobian: the damped step never moves them) leave the target to the
    random guesses of the second round."""
    from torch_manifold import FunctionTask
    from torch_manifold.sampling.seeds import FIRST_ROUND

    circle = FunctionTask(lambda q: (q ** 2).sum(-1, keepdim=True) - 1.0, n=2, m=1,
                          lower=torch.tensor([-2.0, -2.0]), upper=torch.tensor([2.0, 2.0]),
                          periodic=torch.zeros(2, dtype=torch.bool))
    stuck = torch.zeros(FIRST_ROUND, 2, dtype=torch.float64)
    s = sample_manifold(circle, torch.tensor([0.0]), step=0.3, seed=0, q0=stuck, n_guesses=8)
    assert len(s) > 10 and float(s.residual_norm.max()) <= 1e-6
    assert float(s.settings["starts"][0].norm(dim=-1).min()) > 0.99  # a start from the second round, on the circle
