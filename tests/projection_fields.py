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


def near_manifold_starts(samples, count: int, scale: float, seed: int = 0) -> torch.Tensor:
    """``(count, n)`` sample configurations perturbed by Gaussian noise of std ``scale`` (seeded)."""
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(0, samples.q.shape[0], (count,), generator=g)
    return samples.q[idx] + scale * torch.randn(count, samples.q.shape[1], generator=g, dtype=samples.q.dtype)
