"""The task-map interface: ``p = f(q)``, its residual against a target and the residual's Jacobian.

A :class:`TaskMap` is an ``nn.Module`` so that its constants (link lengths, joint origins, joint
limits) are buffers that follow ``.to(device, dtype)`` and ``state_dict``.

Conventions used throughout the library

* ``q: (B, n)`` configurations, ``n = task.n``; a single ``(n,)`` vector is accepted and the
  result then drops the batch dimension.
* ``task.value_dim`` is the size of ``forward(q)`` and of a target; ``task.m`` is the size of the
  residual (the tangent-space task error). They differ for orientation tasks, whose value holds a
  quaternion (4 numbers) but whose error is a rotation vector (3 numbers).
* ``target: (value_dim,)`` or ``(B, value_dim)``; ``task.residual(q, task(q0))`` is zero at ``q0``.
* Computation happens in the module's dtype and device; ``q`` of another dtype (another floating
  dtype, or integers and bools) is converted to it. A task moved to float16/bfloat16 (``task.half()``)
  is refused at use with a :class:`~torch_manifold.errors.ManifoldError`: kinematics in half
  precision (origins rounded to 3 significant digits, angles to ~1e-3 rad) are not answers; keep the
  task in float32 or float64 and pass half-precision ``q`` if you have it (it is converted).
* ``periodic: (n,)`` bool buffer marks joints whose angle wraps to ``[-pi, pi]`` (revolute joints);
  ``lower``/``upper: (n,)`` are joint limits (``-pi, pi`` for unlimited revolute joints, possibly
  infinite for unlimited prismatic joints). :meth:`TaskMap.seed_bounds` gives finite bounds for
  drawing random configurations: the limits where finite, else :data:`SEED_RANGE_REVOLUTE` (rad) or
  :data:`SEED_RANGE_PRISMATIC` (m) about zero.

Two levels of API:

* validated: ``forward``, ``residual``, ``jacobian``, ``residual_and_jacobian`` accept ``(B, n)`` or ``(n,)``
  input of any floating dtype, check shapes, finiteness and targets, and raise
  :class:`~torch_manifold.errors.ManifoldError` naming the problem;
* hot path: :meth:`TaskMap.linearize` ``(q: (B, n), target: (1 or B, value_dim)) -> (r (B, m), J (B, m, n))``
  does no checking at all. ``q`` must already be a ``(B, n)`` tensor in the task's dtype and device and
  ``target`` the output of :meth:`check_target`. Solvers, the sampler and the projection call it once
  per iteration, where validation would cost more than the kinematics.

Subclasses implement ``_value`` (``(B, n) -> (B, value_dim)``), ``linearize`` and optionally ``_residual``.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from ..errors import ManifoldError
from ..validation import as_batch, check_finite

Tensor = torch.Tensor

SEED_RANGE_REVOLUTE = math.pi
"""Half-width (rad) of the seed range of a variable without finite limits (revolute and generic tasks)."""
SEED_RANGE_PRISMATIC = 1.0
"""Half-width (m) of the seed range of a prismatic joint without finite limits."""
_HALF_DTYPES = (torch.float16, torch.bfloat16)


def _version(t: Tensor) -> int | None:
    try:
        return t._version
    except RuntimeError:  # inference tensors and torch.func wrappers have no version counter
        return None


class _TargetMemo:
    """The last few validated targets, by tensor identity and version (input and output unchanged)."""

    def __init__(self, size: int = 4) -> None:
        self._size = size
        self._entries: dict[int, tuple[Tensor, int, Tensor, int]] = {}

    def get(self, target) -> Tensor | None:
        if not isinstance(target, torch.Tensor):
            return None
        hit = self._entries.get(id(target))
        if hit is None or hit[0] is not target or hit[1] != _version(target) or hit[3] != _version(hit[2]):
            return None
        return hit[2]

    def put(self, target, checked: Tensor) -> None:
        if not isinstance(target, torch.Tensor) or target.requires_grad or checked.requires_grad:
            return
        version, checked_version = _version(target), _version(checked)
        if version is None or checked_version is None:
            return
        if len(self._entries) >= self._size:
            self._entries.pop(next(iter(self._entries)))
        self._entries[id(target)] = (target, version, checked, checked_version)

    def __getstate__(self) -> dict:  # copies and pickles start empty
        return {"_size": self._size, "_entries": {}}


class TaskMap(nn.Module):
    """Base class of differentiable task maps ``f: R^n -> task space``.

    Args:
        n: configuration dimension.
        m: residual (task error) dimension.
        value_dim: size of the task value returned by ``forward`` (defaults to ``m``).
        lower, upper: joint limits ``(n,)``; default ``[-pi, pi]``.
        periodic: ``(n,)`` bools, joints whose angle wraps; default all ``True``.
        dtype: dtype of the buffers (float64 by default: kinematics are cheap and exactness matters).
    """

    lower: Tensor
    upper: Tensor
    periodic: Tensor

    def __init__(
        self,
        n: int,
        m: int,
        value_dim: int | None = None,
        lower: Tensor | None = None,
        upper: Tensor | None = None,
        periodic: Tensor | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if int(n) < 1 or int(m) < 1:
            raise ManifoldError(f"task dimensions must be >= 1, got n={n}, m={m}")
        self._n, self._m = int(n), int(m)
        self._derived: dict = {}  # values derived from the limit buffers (see derived())
        self._value_dim = int(value_dim) if value_dim is not None else int(m)
        lower = torch.full((n,), -math.pi, dtype=dtype) if lower is None else torch.as_tensor(lower, dtype=dtype)
        upper = torch.full((n,), math.pi, dtype=dtype) if upper is None else torch.as_tensor(upper, dtype=dtype)
        periodic = torch.ones(n, dtype=torch.bool) if periodic is None else torch.as_tensor(periodic, dtype=torch.bool)
        for name, t in (("lower", lower), ("upper", upper), ("periodic", periodic)):
            if t.shape != (n,):
                raise ManifoldError(f"{name} must have shape ({n},), got {tuple(t.shape)}")
        if bool((lower >= upper).any()):
            raise ManifoldError("joint limits must satisfy lower < upper for every joint")
        self.register_buffer("lower", lower)
        self.register_buffer("upper", upper)
        self.register_buffer("periodic", periodic)
        self._target_cache = _TargetMemo()

    def _apply(self, fn, *args, **kwargs):
        self._target_cache = _TargetMemo()  # checked targets live in the old dtype/device
        return super()._apply(fn, *args, **kwargs)

    # ------------------------------------------------------------------ sizes and placement
    @property
    def n(self) -> int:
        """Configuration dimension."""
        return self._n

    @property
    def m(self) -> int:
        """Residual (task error) dimension."""
        return self._m

    @property
    def value_dim(self) -> int:
        """Size of ``forward(q)`` and of a target."""
        return self._value_dim

    @property
    def dtype(self) -> torch.dtype:
        return self._buffer("lower").dtype

    @property
    def device(self) -> torch.device:
        return self._buffer("lower").device

    def _buffer(self, name: str) -> Tensor:
        """Limit buffer ``name`` (``lower``, ``upper``, ``periodic``) read from the module's buffers: the attribute
        (nn.Module's ``__getattr__`` fallback) costs ~2 us, and the samplers read them many times a call."""
        return self._buffers[name]  # type: ignore[return-value]  # registered in __init__, never None

    # ------------------------------------------------------------------ subclass hooks
    def _value(self, q: Tensor) -> Tensor:  # (B, n) -> (B, value_dim)
        raise NotImplementedError

    def linearize(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Residual ``r: (B, m)`` and its Jacobian ``J: (B, m, n)``, unchecked (the hot path).

        ``q: (B, n)`` in the task's dtype and device; ``target: (1 or B, value_dim)`` from
        :meth:`check_target`. Nothing is validated: use :meth:`residual_and_jacobian` for user input.
        """
        raise NotImplementedError

    def numpy_kernel(self):
        """``linearize`` on float64 numpy arrays, or None (the default: the task has none).

        A task that returns ``f(q (B, n), target (1 or B, value_dim)) -> (r (B, m), J (B, m, n))`` here
        lets the samplers run their small-batch loops on numpy (:mod:`torch_manifold.arrays`); it
        must give the same numbers as :meth:`linearize`.
        """
        return None

    def _residual(self, q: Tensor, target: Tensor) -> Tensor:
        """Residual only; default is the value difference (override for non-Euclidean tasks)."""
        return self._value(q) - target

    def _default_target(self, q: Tensor) -> Tensor:
        """Target used by ``jacobian(q)`` without one: the current value (zero residual)."""
        return self._value(q)

    def _unbounded_seed_range(self) -> Tensor:
        """Half-width ``(n,)`` of the seed range of variables without finite limits (subclasses refine it)."""
        return torch.full((self.n,), SEED_RANGE_REVOLUTE, dtype=self.dtype, device=self.device)

    def derived(self, key, build):
        """A value computed by ``build()`` from the task's limit buffers, kept until they change.

        The samplers ask for the same seed box and configuration space at every call; this keeps them
        (keyed by ``key``) and rebuilds them when ``lower``, ``upper`` or ``periodic`` are modified in place,
        replaced, or moved by ``.to()``.
        """
        lo, hi, per = self._buffers["lower"], self._buffers["upper"], self._buffers["periodic"]  # see _buffer
        stamp = (lo.data_ptr(), lo._version, lo.dtype, lo.device, hi.data_ptr(), hi._version, hi.dtype, hi.device,
                 per.data_ptr(), per._version, per.dtype, per.device)
        hit = self._derived.get(key)
        if hit is not None and hit[0] == stamp:
            return hit[1]
        value = build()
        self._derived[key] = (stamp, value)
        return value

    def seed_bounds(self) -> tuple[Tensor, Tensor]:
        """Finite bounds ``(lower (n,), upper (n,))`` for drawing random seed configurations.

        The joint limits where they are finite; a variable unlimited on both sides gets
        ``[-w, w]`` with ``w`` from :data:`SEED_RANGE_REVOLUTE` / :data:`SEED_RANGE_PRISMATIC`
        (by joint type where the task knows it); one limited on one side only gets ``2 w`` from
        its finite limit.
        """
        return self.derived("seed_bounds", self._seed_bounds)

    def _seed_bounds(self) -> tuple[Tensor, Tensor]:
        width = self._unbounded_seed_range()
        lo, hi = self.lower, self.upper
        lo_ok, hi_ok = torch.isfinite(lo), torch.isfinite(hi)
        lower = torch.where(lo_ok, lo, torch.where(hi_ok, hi - 2 * width, -width))
        upper = torch.where(hi_ok, hi, torch.where(lo_ok, lo + 2 * width, width))
        return lower, upper

    # ------------------------------------------------------------------ validation
    def _check_usable_dtype(self) -> torch.dtype:
        """The task's dtype; refuses a task whose buffers were moved to half precision (see the module docstring)."""
        dtype = self.lower.dtype
        if dtype in _HALF_DTYPES:
            raise ManifoldError(
                f"this {type(self).__name__} is {dtype}: task maps compute in float32 or float64 only "
                "(half-precision kinematics are not accurate answers); call .float() or .double() on the task"
            )
        return dtype

    def _batch(self, q: Tensor) -> tuple[Tensor, bool]:
        lower = self._buffer("lower")  # this runs on every validated call
        dtype = lower.dtype
        if dtype in _HALF_DTYPES:
            self._check_usable_dtype()  # raises
        if isinstance(q, torch.Tensor) and not (q.is_cpu and lower.is_cpu) and q.device != lower.device:
            raise ManifoldError(f"q is on {q.device} but the {type(self).__name__} is on {lower.device}; "
                                "move one with .to()")
        q, single = as_batch(q, self.n)
        return (q if q.dtype == dtype else q.to(dtype)), single

    def check_target(self, target: Tensor | float, batch: int | None = None) -> Tensor:
        """Validate a target and return it as ``(1 or B, value_dim)`` in the module's dtype and device.

        Raises ``ValueError`` for a wrong size, a batch that does not broadcast, or NaN/inf. The
        result for a tensor is remembered (by identity and version, so an in-place change is seen):
        passing the same target again costs a dictionary lookup.
        """
        checked = self._target_cache.get(target)
        if checked is None:
            checked = self._validate_target(target)
            self._target_cache.put(target, checked)
        if batch is not None and checked.shape[0] not in (1, batch):
            raise ManifoldError(f"target batch {checked.shape[0]} does not match q batch {batch}")
        return checked

    def _validate_target(self, target: Tensor | float) -> Tensor:
        """:meth:`check_target` without the batch check and the memo (subclasses extend this one)."""
        dtype = self._check_usable_dtype()
        t = torch.as_tensor(target, dtype=dtype, device=self.device)
        if t.dim() == 0 and self.value_dim == 1:
            t = t.reshape(1)
        if t.dim() == 1:
            t = t.unsqueeze(0)
        if t.dim() != 2 or t.shape[-1] != self.value_dim:
            raise ManifoldError(
                f"target must have shape ({self.value_dim},) or (B, {self.value_dim}) for this "
                f"{type(self).__name__}, got {tuple(torch.as_tensor(target).shape)}"
            )
        check_finite(t, "target")
        return self._normalize_target(t)

    def _normalize_target(self, target: Tensor) -> Tensor:
        """Hook to canonicalise a validated target (e.g. normalise a quaternion)."""
        return target

    # ------------------------------------------------------------------ public API
    def forward(self, q: Tensor) -> Tensor:
        """Task value ``f(q)``: ``q: (B, n)`` -> ``(B, value_dim)``."""
        q, single = self._batch(q)
        p = self._value(q)
        return p[0] if single else p

    def residual(self, q: Tensor, target: Tensor) -> Tensor:
        """Task error ``r(q) = f(q) - p*`` in the tangent space: ``(B, n)`` -> ``(B, m)``."""
        q, single = self._batch(q)
        r = self._residual(q, self.check_target(target, q.shape[0]))
        return r[0] if single else r

    def jacobian(self, q: Tensor, target: Tensor | None = None) -> Tensor:
        """Jacobian ``dr/dq`` of the residual: ``(B, n)`` -> ``(B, m, n)``.

        Without a target the residual is taken against the current value (for orientation
        tasks this gives the world-frame geometric Jacobian).
        """
        q, single = self._batch(q)
        t = self._default_target(q) if target is None else self.check_target(target, q.shape[0])
        J = self.linearize(q, t)[1]
        return J[0] if single else J

    def residual_and_jacobian(self, q: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Residual ``(B, m)`` and its Jacobian ``(B, m, n)`` in one pass (what solvers call)."""
        q, single = self._batch(q)
        r, J = self.linearize(q, self.check_target(target, q.shape[0]))
        return (r[0], J[0]) if single else (r, J)

    def wrap(self, q: Tensor) -> Tensor:
        """Wrap periodic joints of ``q: (..., n)`` to ``[-pi, pi)``; other joints are unchanged."""
        wrapped = torch.remainder(q + math.pi, 2 * math.pi) - math.pi
        return torch.where(self.periodic.to(q.device), wrapped, q)

    def extra_repr(self) -> str:
        return f"n={self.n}, m={self.m}"
