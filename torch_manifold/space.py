"""The configuration space: which joints wrap, which limits are enforced, and distances on it.

One rule for every solver and sampler (``respect_limits``): the limits of a joint are *enforceable* when
they are finite and either the joint does not wrap or its range is narrower than a full turn.
``respect_limits=None`` (the default everywhere) enforces them exactly when some joint with finite limits
does not wrap (e.g. the Panda's limited revolute joints); ``True`` enforces them always, ``False`` never.
Solvers keep enforced joints inside their limits by clipping every iterate (projected Gauss-Newton); the
tracer stops a walk that leaves them.
"""
from __future__ import annotations

import math

import torch

from .arrays import Ops, TorchOps
from .errors import ManifoldError

Tensor = torch.Tensor

_TWO_PI = 2.0 * math.pi


def wrap_difference(diff: Tensor, periodic: Tensor | None) -> Tensor:
    """Wrap a difference ``(..., n)`` to ``[-pi, pi)`` on periodic joints.

    ``periodic``: ``(n,)`` bool, or ``None`` when every joint is periodic (the fast path).
    """
    wrapped = torch.remainder(diff + math.pi, _TWO_PI) - math.pi
    if periodic is None:
        return wrapped
    return torch.where(periodic, wrapped, diff)


class JointSpace:
    """Which joints wrap and which limits are enforced, resolved once so the hot loops do the fewest ops.

    Args:
        periodic: ``(n,)`` bool mask of joints that wrap to ``[-pi, pi)``.
        lower, upper: ``(n,)`` limits of the enforced joints (``None``: nothing enforced).
        limited: ``(n,)`` bool mask of the joints whose limits are enforced.

    ``mask`` is ``None`` when every joint wraps and ``wrap`` is then a single remainder; when no joint
    wraps ``wrap`` is the identity. ``constrain`` wraps and clips (the solvers' projection).
    """

    def __init__(self, periodic: Tensor, lower: Tensor | None = None, upper: Tensor | None = None,
                 limited: Tensor | None = None, xp: Ops = TorchOps) -> None:
        self.xp = xp
        self.periodic = periodic
        self.all = bool(periodic.all())
        self.none = not bool(periodic.any())
        self.mask = None if self.all else periodic
        self.limited = limited if limited is not None and bool(limited.any()) else None
        if self.limited is not None:
            assert lower is not None and upper is not None
            self.lower = xp.where(self.limited, lower, -math.inf)
            self.upper = xp.where(self.limited, upper, math.inf)

    def for_arrays(self, xp: Ops) -> JointSpace:
        """The same space for arrays of another vocabulary (:mod:`torch_manifold.arrays`), built once."""
        if xp is self.xp:
            return self
        if self.xp is not TorchOps:
            raise ManifoldError("JointSpace.for_arrays converts from a torch space only")
        variants: dict[str, JointSpace] = self.__dict__.setdefault("_variants", {})
        if xp.name not in variants:
            conv = xp.from_torch
            variants[xp.name] = (JointSpace(conv(self.periodic), xp=xp) if self.limited is None else
                                 JointSpace(conv(self.periodic), conv(self.lower), conv(self.upper),
                                            conv(self.limited), xp=xp))
        return variants[xp.name]

    @property
    def enforces_limits(self) -> bool:
        """Whether some joint's limits are enforced."""
        return self.limited is not None

    def inside(self, q: Tensor) -> Tensor:
        """``(...,)`` bool: ``q: (..., n)`` is within every enforced limit."""
        if self.limited is None:
            return self.xp.flags(q.shape[:-1], q, True)
        return ((q >= self.lower) & (q <= self.upper)).all(-1)

    def constrain(self, q: Tensor) -> Tensor:
        """Wrap periodic joints and clip enforced joints to their limits."""
        q = self.wrap(q)
        if self.limited is None:
            return q
        return self.xp.clip(q, self.lower, self.upper)

    def wrap(self, q: Tensor) -> Tensor:
        """``q: (..., n)`` with periodic joints wrapped to ``[-pi, pi)``."""
        if self.none:
            return q
        wrapped = self.xp.remainder(q + math.pi, _TWO_PI) - math.pi
        return wrapped if self.mask is None else self.xp.where(self.mask, wrapped, q)

    def wrap_outside(self, q: Tensor) -> Tensor:
        """Torch ``q: (..., n)`` with the periodic entries outside ``[-pi, pi)`` wrapped into it; every other entry
        keeps its bits (:meth:`wrap` rounds in-range angles by an ulp, and a half-precision ``q`` by far more).
        Differentiable (the wrap shifts by a constant); half precision is wrapped in float32."""
        if self.none:
            return q
        stray = (q < -math.pi) | (q >= math.pi)
        if self.mask is not None:
            stray = stray & self.mask
        if not bool(stray.any()):
            return q
        x = q.float() if q.dtype in (torch.float16, torch.bfloat16) else q
        wrapped = (torch.remainder(x + math.pi, _TWO_PI) - math.pi).to(q.dtype)
        wrapped = torch.where(wrapped >= math.pi, torch.nextafter(wrapped, torch.zeros_like(wrapped)), wrapped)
        return torch.where(stray, wrapped, q)

    def round_to(self, q: Tensor, dtype: torch.dtype) -> Tensor:
        """Torch ``q: (..., n)`` (inside the space: wrapped and within the enforced limits) rounded to the floating
        ``dtype``, still inside when read back in ``q``'s dtype: an entry that rounded past an enforced limit or onto
        ``+pi`` on a periodic joint moves one step of ``dtype`` back in."""
        out = q.to(dtype)
        if out.dtype == q.dtype:
            return out
        back = out.to(q.dtype)
        inward = torch.zeros_like(out)
        if self.limited is not None:
            inward = torch.where(back < self.lower, math.inf, torch.where(back > self.upper, -math.inf, inward))
        if not self.none:
            over = back >= math.pi if self.mask is None else self.mask & (back >= math.pi)
            inward = torch.where(over, -math.inf, inward)
        return torch.where(inward != 0, torch.nextafter(out, inward), out)

    def sqdist(self, a: Tensor, b: Tensor) -> Tensor:
        """Squared periodic distance with broadcasting over leading dims."""
        d = self.wrap(a - b)
        return (d * d).sum(-1)


def resolve_space(task, periodic: Tensor | bool | None = None, respect_limits: bool | None = None) -> JointSpace:
    """The :class:`JointSpace` of ``task`` under the library's rules (module docstring).

    ``periodic``: ``None`` the task's ``periodic`` buffer, ``True``/``False`` all/no joints, or a ``(n,)`` mask.
    ``respect_limits``: ``None`` (auto), ``True`` or ``False``.
    """
    derived = getattr(task, "derived", None)
    if callable(derived) and (periodic is None or isinstance(periodic, bool)):
        return derived(("space", periodic, respect_limits), lambda: _space(task, periodic, respect_limits))
    return _space(task, periodic, respect_limits)


def _space(task, periodic: Tensor | bool | None, respect_limits: bool | None) -> JointSpace:
    mask = resolve_periodic(task, periodic).periodic
    finite = torch.isfinite(task.lower) & torch.isfinite(task.upper)
    narrow = (task.upper - task.lower) < _TWO_PI - 1e-9
    enforce = finite & (~mask | narrow)
    on = bool((finite & ~mask).any()) if respect_limits is None else bool(respect_limits)
    if not on or not bool(enforce.any()):
        return JointSpace(mask)
    return JointSpace(mask, task.lower, task.upper, enforce)


def resolve_periodic(task, periodic: Tensor | bool | None) -> JointSpace:
    """``None``: the task's ``periodic`` buffer; ``True``/``False``: all/no joints; or a ``(n,)`` mask."""
    if periodic is None:
        mask = task.periodic
    elif isinstance(periodic, bool):
        mask = torch.full((task.n,), periodic, dtype=torch.bool, device=task.device)
    else:
        mask = torch.as_tensor(periodic, dtype=torch.bool, device=task.device)
        if mask.shape != (task.n,):
            raise ManifoldError(f"periodic must be a bool or have shape ({task.n},), got {tuple(mask.shape)}")
    return JointSpace(mask)


def min_distance_within_groups(
    x: Tensor, gx: Tensor, s: Tensor, gs: Tensor, space: JointSpace, chunk: int = 1 << 22
) -> Tensor:
    """For each row of ``x: (Q, n)`` the periodic distance to the nearest row of ``s: (N, n)``
    with the same group id (``gx: (Q,)``, ``gs: (N,)``); ``inf`` where the group has no rows.

    Works in chunks of about ``chunk`` pairwise entries so memory stays bounded.
    """
    Q = x.shape[0]
    out = x.new_full((Q,), float("inf"))
    if Q == 0 or s.shape[0] == 0:
        return out
    rows = max(1, chunk // max(1, s.shape[0] * x.shape[1]))
    for a in range(0, Q, rows):
        b = min(Q, a + rows)
        d2 = space.sqdist(x[a:b, None, :], s[None, :, :])
        d2 = torch.where(gx[a:b, None] == gs[None, :], d2, torch.inf)
        out[a:b] = d2.amin(1)
    return out.sqrt()
