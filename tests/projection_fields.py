"""Real fields for the projection/integration tests: ManifoldGP fitted on samples from the real sampler.

Built once per test session (``lru_cache``); each takes well under a second.
"""
from __future__ import annotations

from functools import lru_cache

import torch

from torch_manifold import ManifoldGP, PlanarArm, robots
from torch_manifold.sampling import sample_manifold

PLANAR_LINKS = (0.3, 0.25, 0.2)
PLANAR_TARGET = (0.35, 0.25)
PANDA_REFERENCE = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)


@lru_cache(maxsize=None)
def planar(step: float = 0.3):
    """``(task, target, gp, samples)`` for the 3-link planar arm, xy task (1-D manifold in R^3)."""
    task = PlanarArm(PLANAR_LINKS)
    target = torch.tensor(PLANAR_TARGET, dtype=torch.float64)
    samples = sample_manifold(task, target, step=step, seed=0)
    return task, target, ManifoldGP.fit(samples), samples


@lru_cache(maxsize=None)
def panda(step: float = 0.2):
    """``(task, target, gp, samples)`` for the Panda pose task (1-D manifold in R^7, within joint limits)."""
    task = robots.load("panda", kind="pose")
    q_ref = torch.tensor(PANDA_REFERENCE, dtype=torch.float64)
    target = task(q_ref)
    samples = sample_manifold(task, target, step=step, seed=0, q0=q_ref, respect_limits=True)
    return task, target, ManifoldGP.fit(samples), samples


def planar_residual(q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``|f(q) - p*|`` of the 3-link planar arm from its closed form (sums of cosines and sines), independent
    of the library's task map."""
    q = q.double()
    angles = torch.cumsum(q, dim=-1)
    links = torch.tensor(PLANAR_LINKS, dtype=torch.float64)
    xy = torch.stack(((links * torch.cos(angles)).sum(-1), (links * torch.sin(angles)).sum(-1)), -1)
    return (xy - target.double()).norm(dim=-1)


def near_manifold_starts(samples, count: int, scale: float, seed: int = 0) -> torch.Tensor:
    """``(count, n)`` sample configurations perturbed by Gaussian noise of std ``scale`` (seeded)."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, samples.q.shape[0], (count,), generator=g)
    return samples.q[idx] + scale * torch.randn(count, samples.q.shape[1], generator=g, dtype=samples.q.dtype)


class CircleField:
    """Analytic field of the unit circle in R^2 (satisfies the ``Field`` protocol), optionally miscalibrated.

    The reported distance is ``distance_scale * |r - 1|`` with ``phi = exp(-d^2 / (2 l^2))`` and
    ``grad phi = -phi d / l^2 * u`` (``u = q / r`` times the side's sign), so the paper's and the mean-shift
    steps both move ``distance_scale * |r - 1|`` towards the circle; the reported ``grad d`` is
    ``gradient_scale * u``, so the Gauss-Newton step moves ``distance_scale / gradient_scale * |r - 1|``.
    With both scales 1 it is the exact Euclidean distance (``|grad d| = 1``) and every step lands on the
    closest point; with ``distance_scale > 2`` every step overshoots past the circle and lands farther
    from it than it started (what the projection's no-progress safeguard must refuse).
    """

    n = 2
    lengthscale = 0.5

    def __init__(self, distance_scale: float = 1.0, gradient_scale: float = 1.0) -> None:
        self.distance_scale = float(distance_scale)
        self.gradient_scale = float(gradient_scale)

    def query(self, q):
        from torch_manifold import FieldQuery

        r = q.norm(dim=-1, keepdim=True)
        u = torch.sign(r - 1.0) * q / r
        d = self.distance_scale * (r - 1.0).abs()
        phi = torch.exp(-(d**2) / (2 * self.lengthscale**2))
        g = -phi * d / self.lengthscale**2 * u
        return FieldQuery(phi.squeeze(-1), d.squeeze(-1), g, self.gradient_scale * u)


class HoleyCircleField(CircleField):
    """The circle field, but unable to answer (NaN) for x > 5."""

    def query(self, q):
        from torch_manifold import FieldQuery

        res = super().query(q)
        bad = q[:, 0] > 5
        nan = torch.full_like(res.distance, float("nan"))
        return FieldQuery(
            torch.where(bad, nan, res.phi), torch.where(bad, nan, res.distance),
            torch.where(bad.unsqueeze(-1), float("nan"), res.gradient),
            torch.where(bad.unsqueeze(-1), float("nan"), res.distance_gradient),
        )


class ConstantField:
    """A field with ``phi = 0.5`` everywhere: a positive distance and a zero gradient (nowhere to go)."""

    n = 2
    lengthscale = 0.5

    def query(self, q):
        import math

        from torch_manifold import FieldQuery

        phi = torch.full(q.shape[:-1], 0.5, dtype=q.dtype)
        d = torch.full_like(phi, self.lengthscale * math.sqrt(2 * math.log(2.0)))
        return FieldQuery(phi, d, torch.zeros_like(q), torch.zeros_like(q))


class CountingField:
    """Wraps a field and counts its ``query`` calls and the batch sizes they saw."""

    def __init__(self, field) -> None:
        self.field = field
        self.n = field.n
        self.lengthscale = getattr(field, "lengthscale", None)
        self.batches: list[int] = []

    def query(self, q):
        self.batches.append(q.shape[0])
        return self.field.query(q)


class HeavyTailCircleField(CircleField):
    """The unit circle with a heavy-tailed ``phi = 1 / (1 + s^2)`` (``s = |r - 1|``, ``l = 1``): far out
    (``s > 1``) the mean-shift step ``l^2 |g| / phi = 2 s / (1 + s^2)`` *lengthens* as ``phi`` grows on the way
    in, so a safeguard that demands a shorter step at every accepted step refuses real progress."""

    def __init__(self, lengthscale: float = 1.0) -> None:
        super().__init__()
        self.lengthscale = float(lengthscale)  # > 1: the mean-shift steps are that many times too long, squared

    def query(self, q):
        from torch_manifold import FieldQuery

        r = q.norm(dim=-1, keepdim=True)
        u = torch.sign(r - 1.0) * q / r
        s = (r - 1.0).abs()
        phi = 1.0 / (1.0 + s * s)
        g = -2.0 * s * phi * phi * u
        return FieldQuery(phi.squeeze(-1), s.squeeze(-1), g, u)


class WobblyCircleField(CircleField):
    """The circle field with ``phi`` scaled by ``1 + wobble * cos(3e4 r)``: a deterministic stand-in for the
    round-off of a float32 GP query (a few 1e-6 relative), which near the circle exceeds the true gain in ``phi``
    of a step."""

    def __init__(self, distance_scale: float = 1.0, wobble: float = 4e-6) -> None:
        super().__init__(distance_scale)
        self.wobble = float(wobble)

    def query(self, q):
        from torch_manifold import FieldQuery

        res = super().query(q)
        scale = 1.0 + self.wobble * torch.cos(3e4 * q.norm(dim=-1))
        return FieldQuery(res.phi * scale, res.distance, res.gradient * scale.unsqueeze(-1), res.distance_gradient)
