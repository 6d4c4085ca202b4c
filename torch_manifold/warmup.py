"""Compile (or load from numba's cache) every compiled loop of the library once, outside any timed call.

numba builds a loop's machine code on its first call and caches it on disk (:mod:`torch_manifold.jit`): on a fresh
install the first ``sample_manifold`` would otherwise spend tens of seconds compiling. :func:`warm_up` runs each
compiled path on a small problem (the planar arm and the Panda: traversal, zigzag, limits and wrapped joints,
random IK, the GP's fit, queries and projection, the collision model's clearance) and reports how long each part
took: compile time on an empty cache, load time on a warm one. ``torch-manifold warmup`` and ``scripts/install.sh``
call it; the demo calls it before timing anything.
"""
from __future__ import annotations

import time
from typing import Callable

from .jit import cache_location, numba_available

#: the parts :func:`warm_up` runs, in order.
PARTS = ("planar sampling", "panda sampling", "gp field", "collision")
#: the parts ``torch-manifold demo`` uses.
DEMO_WARMUP = ("panda sampling", "gp field")


def _planar() -> None:
    import torch

    from .sampling import random_ik_samples, sample_manifold
    from .tasks import PlanarArm

    arm, target = PlanarArm((0.3, 0.25, 0.2)), torch.tensor([0.3, 0.4], dtype=torch.float64)
    sample_manifold(arm, target, step=0.3, seed=0)
    sample_manifold(arm, target, method="zigzag", step=0.3, seed=0)
    random_ik_samples(arm, target, 8, seed=1)


def _panda() -> None:
    import torch

    from . import robots
    from .sampling import random_ik_samples, sample_manifold

    panda = robots.load("panda", kind="pose")
    pose = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # the demo's: gripper down
    sample_manifold(panda, pose, step=0.5, seed=0, respect_limits=True, max_components=4)
    sample_manifold(panda, pose, step=0.5, periodic=True, seed=0)
    random_ik_samples(panda, pose, 8, seed=1, periodic=True)


def _gp() -> None:
    import torch

    from .gp import ManifoldGP
    from .projection import project

    t = torch.linspace(0.0, 4.0, 24, dtype=torch.float64)
    X = torch.stack((torch.cos(t), torch.sin(t), 0.3 * t), -1)
    for kw in ({"periodic": False}, {"periodic": True, "distance": "two_scale"}):
        gp = ManifoldGP.fit(X, **kw)
        gp.query(X[0] + 0.05)
        gp.query(X[:4] + 0.05), gp.variance(X[:4] + 0.05)
        project(gp, X[:1] + 0.05, max_steps=1)
        project(gp, X.repeat(3, 1) + 0.05, max_steps=1)  # a large batch: torch's own first-call set-up


def _collision() -> None:
    import torch

    from . import robots
    from .collision import CollisionModel, Sphere

    model = CollisionModel.from_task(robots.load("panda"), obstacles=[Sphere([0.45, 0.1, 0.5], 0.1)])
    q = torch.linspace(-1.0, 1.0, 14, dtype=torch.float64).reshape(2, 7)
    model.smooth_distance_and_gradient(q, smooth=0.01)
    model(q)


_WORK: dict[str, Callable[[], None]] = dict(zip(PARTS, (_planar, _panda, _gp, _collision)))


def warm_up(parts: tuple[str, ...] = PARTS) -> dict[str, float]:
    """Run the compiled paths of ``parts`` (names of :data:`PARTS`) once; returns the seconds each took (empty
    where numba is not installed or switched off: nothing to compile)."""
    unknown = [p for p in parts if p not in _WORK]
    if unknown:
        from .errors import ManifoldError

        raise ManifoldError(f"unknown warm-up parts {unknown}; choose from {PARTS}")
    if not numba_available():
        return {}
    cache_location()
    seconds: dict[str, float] = {}
    for name in parts:
        t0 = time.perf_counter()
        _WORK[name]()
        seconds[name] = time.perf_counter() - t0
    return seconds


def warmup_report(seconds: dict[str, float]) -> str:
    """The lines ``torch-manifold warmup`` prints: seconds per part, the total and where the cache is."""
    if not seconds:
        return "numba is not installed or switched off (TORCH_MANIFOLD_NUMBA=0): nothing to compile"
    width = max(len(name) for name in seconds)
    lines = [f"{name.ljust(width)}  {s:7.2f} s" for name, s in seconds.items()]
    lines.append(f"{'total'.ljust(width)}  {sum(seconds.values()):7.2f} s  (numba cache: {cache_location()})")
    return "\n".join(lines)
