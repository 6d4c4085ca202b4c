"""``ManifoldGP``: the shifted GP implicit surface of a solution manifold (paper Sec. III-B).

``phi(q) ~ GP(1, k)`` with the SE kernel and observations ``y = 1`` at the samples: ``alpha = K^{-1} y``,
``phi(q) = k(X, q)^T alpha`` (no prior mean is subtracted: that would make ``alpha = 0``); ``phi ~ 1`` on the
manifold, ``-> 0`` far away; the distance is the kernel inversion of :mod:`.distance` (single-scale, or
two-scale with ``distance="two_scale"``). Fits in :mod:`.fitting`, kernel sums in :mod:`.evaluation`, per-dtype
query constants in :mod:`.plan`, variance and conditioning in :mod:`.diagnostics`.

Queries: ``q: (B, n)`` or ``(n,)``; a ``(0, n)`` batch gives empty results. They run in ``q``'s floating dtype
(float16/bfloat16 in float32, returned in the caller's dtype; integer/bool ``q`` in the model's dtype) on the
model's device. Features are clamped to a box well beyond the cap, so finite extremes give the capped distance,
never NaN. Batched queries are chunked (``chunk_elements`` kernel entries at most) and, from
``LOCAL_QUERY_MIN_SAMPLES`` samples on, visit only samples within ``max_distance + 2 l`` (exact to round-off).
float32 queries carry an absolute gradient error ``~ eps_32 |x| / l^2``; use float64 where ``d << l``.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from ..errors import ManifoldError
from ..field import FieldIteration, FieldQuery
from ..validation import as_batch, check_positive
from . import diagnostics
from .compiled_field import check_backend, compiled_answer, compiled_iteration, compiled_variance, fits
from .evaluation import transforms_active
from .fitting import FitResult, choose_hyper_parameters, fit_arrays, fit_compiled, read_samples
from .hyper import DEFAULT_NOISE, checked_hyper_parameters
from .kernels import SEKernel, small_tensor
from .plan import LOCAL_QUERY_MIN_SAMPLES, QueryPlan, cached_plan, compute_dtype
from .state import StateDictMixin
from .torch_query import centred_features, field_answer, phi_and_gradient, single_query

__all__ = ["ManifoldGP", "FieldQuery", "LOCAL_QUERY_MIN_SAMPLES", "MAX_DISTANCE_IN_LENGTHSCALES"]

Tensor = torch.Tensor

#: default cap of the distance, in length-scales (its phi floor, exp(-32), is representable in float32).
MAX_DISTANCE_IN_LENGTHSCALES = 8.0


class ManifoldGP(StateDictMixin, nn.Module):
    """GP implicit surface with value, gradient, distance and variance queries.

    Build with :meth:`fit`. Buffers (all follow ``.to()`` and ``state_dict``): ``X (N, D)`` centred
    kernel features of the samples, ``center (D,)``, ``x_sq (N,)``, ``alpha (N,)``, ``L (N, N)`` (lower
    Cholesky factor of ``K``; empty ``(0, 0)`` for the scalable fit), ``noise``, ``jitter``,
    ``max_distance`` (0-d), ``scale_ratio``/``alpha2`` (two-scale), ``source`` (wrap mode: the sample of
    each row of ``X``). ``kernel`` holds ``lengthscale`` and the ``periodic`` mask.

    Args:
        n: configuration dimension.
        lengthscale, noise: kernel length-scale ``l`` and noise variance ``sigma^2``.
        periodic: ``None``/``False`` (Euclidean kernel, as in the paper), ``True`` or an ``(n,)`` mask of joints
            that use the smooth chordal difference ``2 sin(dq / 2)`` (see :mod:`torch_manifold.gp.kernels`).
        max_distance: distance cap (default ``8 l``).
        chunk_elements: most kernel entries held at once by a query (memory budget).
        scale_ratio: ``l_2 / l > 1`` of a two-scale model (``None``: single-scale).
        periodic_mode: ``"chordal"`` or ``"wrap"`` (see :meth:`fit`).
        backend: ``"auto"`` (the compiled small-batch path of :mod:`.compiled_field` where it serves a call, the
            torch path elsewhere) or ``"torch"`` (always the torch path, the reference).
    """

    kernel: SEKernel
    X: Tensor
    center: Tensor
    x_sq: Tensor
    alpha: Tensor
    L: Tensor
    alpha2: Tensor
    source: Tensor
    noise: Tensor
    jitter: Tensor
    max_distance: Tensor
    scale_ratio: Tensor

    def __init__(
        self, n: int, lengthscale: float = 1.0, noise: float = DEFAULT_NOISE, periodic: bool | Tensor | None = None,
        max_distance: float | None = None, chunk_elements: int = 1 << 17, scale_ratio: float | None = None,
        periodic_mode: str = "chordal", backend: str = "auto",
    ) -> None:
        super().__init__()
        kernel = SEKernel(n, lengthscale, periodic, periodic_mode)
        self._modules["kernel"] = kernel
        # plain attributes and buffers written directly: nn.Module's __setattr__ and register_buffer cost ~4 us a
        # call, which was most of a small model's fit
        self.__dict__.update(_backend=check_backend(backend), _cache={}, _chunk_elements=int(chunk_elements),
                             _local_queries=True, method="unfitted", fit_info={})
        D, buffers = kernel.feature_dim, self._buffers
        for name, shape in (("X", (0, D)), ("center", (D,)), ("x_sq", (0,)), ("alpha", (0,)), ("L", (0, 0)),
                            ("alpha2", (0,))):
            buffers[name] = torch.from_numpy(np.zeros(shape))
        buffers["source"] = torch.from_numpy(np.zeros(0, dtype=np.int64))
        _, noise, cap, ratio = checked_hyper_parameters(lengthscale, noise, max_distance, scale_ratio,
                                                        MAX_DISTANCE_IN_LENGTHSCALES)
        for name, value in (("noise", noise), ("jitter", 0.0), ("max_distance", cap), ("scale_ratio", ratio)):
            buffers[name] = small_tensor(value, np.float64)
        self._cache: dict[tuple, QueryPlan]
        self.fit_info: dict[str, Any]

    def _set_hyper_parameters(
        self, lengthscale: float, noise: float, max_distance: float | None, scale_ratio: float | None
    ) -> None:
        """Validate and store ``l``, ``sigma^2``, the cap (default ``8 l``) and ``l_2 / l`` (0: single-scale)."""
        values = checked_hyper_parameters(lengthscale, noise, max_distance, scale_ratio, MAX_DISTANCE_IN_LENGTHSCALES)
        buffers: dict[str, Any] = self._buffers  # direct reads: nn.Module's __getattr__ costs ~1 us a buffer
        kernel: Any = self._modules["kernel"]
        targets = (kernel._buffers["lengthscale"], buffers["noise"], buffers["max_distance"], buffers["scale_ratio"])
        for buffer, value in zip(targets, values):
            buffer.fill_(value)
        self._cache.clear()

    # ------------------------------------------------------------------ construction
    @classmethod
    def fit(
        cls, samples_or_q: Any, lengthscale: float | None = None, noise: float | None = None,
        periodic: bool | Tensor | None = None, method: str = "exact", max_distance: float | None = None,
        chunk_elements: int = 1 << 17, distance: str = "paper", scale_ratio: float | None = None,
        keep_factor: bool = True, periodic_mode: str = "chordal", only_free: bool = True, backend: str = "auto",
        **solver_options: Any,
    ) -> ManifoldGP:
        """Fit the GP to samples on the manifold (inputs are detached: the fit keeps no autograd graph).

        Args:
            samples_or_q: ``(N, n)`` tensor or a ``ManifoldSamples``-like object with ``.q (N, n)``; its
                ``settings["step"]`` feeds the default length-scale rule and its ``settings["periodic"]``
                (``(n,)`` bool, the joints the sampler wrapped) the default kernel.
            lengthscale: ``l``; default :func:`~torch_manifold.gp.hyper.default_lengthscale` (``~ step``).
            noise: ``sigma^2``; default :data:`~torch_manifold.gp.hyper.DEFAULT_NOISE`.
            periodic: ``None`` (default): the samples' ``settings["periodic"]`` mask when they carry one, so that
                ``q`` and ``q + 2 pi`` on a wrapped joint are the same configuration; a raw ``(N, n)`` tensor (or
                samples without the mask) gets the Euclidean kernel of the paper. ``False``: Euclidean;
                ``True`` or an ``(n,)`` mask: periodic-aware kernel on those joints.
            method: ``"exact"`` (dense Cholesky, the paper's model), ``"sparse"`` (truncated-kernel
                preconditioned CG, see :mod:`torch_manifold.gp.sparse`) or ``"auto"`` (sparse above
                :data:`~torch_manifold.gp.fitting.AUTO_SPARSE_ABOVE` samples, except in wrap mode).
            distance: ``"paper"`` (single-scale kernel inversion) or ``"two_scale"`` (curvature-corrected,
                see :mod:`.distance`; default length-scale rule ``TWO_SCALE_LENGTHSCALE_PER_STEP * step``).
            scale_ratio: ``l_2 / l`` of the two-scale distance (default
                :data:`~torch_manifold.gp.hyper.TWO_SCALE_RATIO`, or ``PERIODIC_TWO_SCALE_RATIO`` with a periodic
                kernel).
            periodic_mode: ``"chordal"`` (smooth ``2 sin(dq / 2)`` difference) or ``"wrap"`` (periodised SE
                kernel through ghost images of the samples near the ``+-pi`` faces: geodesic torus distance;
                exact fit only; see :mod:`torch_manifold.gp.kernels`).
            keep_factor: keep the exact fit's ``(N, N)`` Cholesky factor as a buffer (exact variance); with
                ``False`` the factor is dropped (``N^2`` memory and state-dict size saved) and ``variance`` is local.
            only_free: samples traced with a collision checker (``sample_manifold(..., collision=...)``) are
                fitted on their free samples only, so the field encodes the free manifold; ``False`` fits all.
            backend: ``"auto"``: the exact fit of at most ``COMPILED_MAX_SAMPLES`` samples (Euclidean or chordal
                kernel) and small float64 queries run compiled (:mod:`.compiled_field`); ``"torch"``: the torch path.
            solver_options: passed to the sparse solver (``cutoff``, ``tol``, ``max_iter``, ``leaf_size``, ``overlap``).

        Returns:
            the fitted module (float64 buffers on the samples' device); ``gp.fit_info`` holds timings/solver info.
        """
        data = read_samples(samples_or_q, only_free)
        if distance not in ("paper", "two_scale"):
            raise ManifoldError(f"distance must be 'paper' or 'two_scale', got {distance!r}")
        two = distance == "two_scale"
        s2 = DEFAULT_NOISE if noise is None else check_positive(noise, "noise")
        periodic = data.periodic if periodic is None else periodic
        gp = cls(data.q.shape[1], 1.0, s2, periodic, max_distance, chunk_elements, None, periodic_mode, backend)
        if data.q.device != gp.X.device:
            gp = gp.to(data.q.device)
        if not solver_options and data.q.is_cpu and fits(gp.kernel, data.q.shape[0], method, backend):
            l, ratio, result = fit_compiled(gp.kernel, data, lengthscale, scale_ratio, two, s2, keep_factor)
        else:
            features = gp.kernel.features(data.q)
            l, ratio = choose_hyper_parameters(gp.kernel, features, data.step, lengthscale, scale_ratio, two)
            l2 = l * ratio if two else None
            result = fit_arrays(gp.kernel, features, l, l2, s2, method, keep_factor, **solver_options)
        gp._set_hyper_parameters(l, s2, max_distance, ratio if two else None)
        gp._store(result)
        return gp

    def _store(self, fit: FitResult) -> None:
        """Take the buffers of a :class:`~torch_manifold.gp.fitting.FitResult`."""
        buffers = self._buffers  # direct writes (nn.Module's __setattr__ costs ~4 us a buffer)
        buffers["X"] = fit.X.contiguous()
        buffers["center"] = fit.center
        buffers["x_sq"] = (fit.X * fit.X).sum(-1) if fit.x_sq is None else fit.x_sq
        buffers["alpha"] = fit.alpha
        buffers["L"] = fit.L
        buffers["alpha2"] = fit.alpha2
        buffers["source"] = fit.source
        buffers["jitter"] = small_tensor(float(fit.jitter), np.float64, fit.X.device)
        self.__dict__.update(method=fit.method, fit_info=fit.info)
        self._cache.clear()

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Configuration dimension."""
        return self._modules["kernel"]._buffers["periodic"].shape[0]  # type: ignore[union-attr]  # direct reads

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of the fitted buffers (float64 unless moved with ``.to()``): the field's dtype."""
        return self._buffers["X"].dtype  # type: ignore[union-attr]

    @property
    def device(self) -> torch.device:
        """The device of the fitted buffers: the field's device."""
        return self._buffers["X"].device  # type: ignore[union-attr]

    @property
    def lengthscale(self) -> float:
        return self._modules["kernel"]._buffers["lengthscale"].item()  # type: ignore[union-attr]

    @property
    def two_scale(self) -> bool:
        """Whether ``distance`` uses the curvature-corrected two-scale inversion."""
        return self.alpha2.numel() > 0

    @property
    def num_samples(self) -> int:
        """Number of samples (without the periodic images of wrap mode)."""
        if self.source.numel() == 0:
            return self.X.shape[0]
        return int((self.source == torch.arange(self.source.numel(), device=self.source.device)).sum())

    @property
    def samples(self) -> Tensor:
        """The configurations the model was fitted on, ``(N, n)`` (without wrap mode's images), recovered from the
        stored features (:meth:`~torch_manifold.gp.kernels.SEKernel.configurations`: periodic joints in
        ``(-pi, pi]``); ``(0, n)`` before a fit. A field's optional ``samples`` member (:mod:`torch_manifold.field`):
        points known to lie on the manifold, e.g. the goal candidates of
        :func:`~torch_manifold.planning.plan_to_manifold`."""
        X = self.X
        if self.source.numel():
            X = X[self.source == torch.arange(self.source.numel(), device=self.source.device)]
        if X.shape[0] == 0:
            return X.new_zeros(0, self.n)
        return self.kernel.configurations(X + self.center)

    @property
    def is_fitted(self) -> bool:
        return self._buffers["X"].shape[0] > 0  # type: ignore[union-attr]

    @property
    def chunk_elements(self) -> int:
        """Most kernel entries a query holds at once (setting it drops the cached query constants)."""
        return self._chunk_elements

    @chunk_elements.setter
    def chunk_elements(self, value: int) -> None:
        self._chunk_elements = int(value)
        self._cache.clear()

    @property
    def backend(self) -> str:
        """``"auto"`` (compiled small-batch queries where they serve) or ``"torch"`` (the reference path only)."""
        return self._backend

    @backend.setter
    def backend(self, value: str) -> None:
        self._backend = check_backend(value)

    @property
    def local_queries(self) -> bool:
        """Batched queries visit only samples near each query group (for ``N >= LOCAL_QUERY_MIN_SAMPLES``)."""
        return self._local_queries

    @local_queries.setter
    def local_queries(self, value: bool) -> None:
        self._local_queries = bool(value)
        self._cache.clear()

    # ------------------------------------------------------------------ internals
    def _plan(self, dtype: torch.dtype, device: torch.device) -> QueryPlan:
        """The cached :class:`QueryPlan` for queries computed in ``dtype`` on ``device`` (:func:`.plan.cached_plan`)."""
        return cached_plan(self, dtype, device)

    def _compiled(self, q: Tensor) -> FieldQuery | None:
        """The compiled small-batch answer to ``q`` where that path serves it (:mod:`.compiled_field`), else None."""
        return compiled_answer(self, q) if self._backend == "auto" else None

    def _prepare(self, q: Tensor) -> tuple[Tensor, bool, torch.dtype]:
        """Validate ``q``; return it as ``(B, n)`` in its computation dtype, whether it was one ``(n,)``
        vector, and the dtype to answer in."""
        q, single = as_batch(q, self.n)
        if not q.is_floating_point():
            q = q.to(self.X.dtype)
        out_dtype = q.dtype
        return q.to(compute_dtype(out_dtype)), single, out_dtype

    @staticmethod
    def _out(x: Tensor, single: bool, dtype: torch.dtype) -> Tensor:
        x = x[0] if single else x
        return x if x.dtype == dtype or x.dtype == torch.bool else x.to(dtype)

    # ------------------------------------------------------------------ public queries
    def forward(self, q: Tensor) -> Tensor:
        """GP mean ``phi(q)``: ``(B, n) -> (B,)`` (``(n,) -> ()``)."""
        fast = self._compiled(q)
        if fast is not None:
            return fast.phi
        q, single, dtype = self._prepare(q)
        plan = self._plan(q.dtype, q.device)
        phi, _ = phi_and_gradient(plan.kernel, q, centred_features(q, plan), plan.c, need_grad=False)
        return self._out(phi, single, dtype)

    def gradient(self, q: Tensor) -> Tensor:
        """Analytic ``grad phi(q)``: ``(B, n) -> (B, n)``."""
        fast = self._compiled(q)
        if fast is not None:
            return fast.gradient
        q, single, dtype = self._prepare(q)
        plan = self._plan(q.dtype, q.device)
        grad = phi_and_gradient(plan.kernel, q, centred_features(q, plan), plan.c, need_grad=True)[1]
        assert grad is not None
        return self._out(grad, single, dtype)

    def distance(self, q: Tensor) -> Tensor:
        """Distance ``d(q)`` (see :mod:`.distance`), capped at ``max_distance``: ``(B,)``."""
        fast = self._compiled(q)
        if fast is not None:
            return fast.distance
        q, single, dtype = self._prepare(q)
        return self._out(field_answer(self._plan(q.dtype, q.device), q, need_grad=False)[2].distance, single, dtype)

    def distance_gradient(self, q: Tensor) -> Tensor:
        """``grad d(q)`` (``-l^2 grad phi / (phi d)`` single-scale; 0 on the manifold and at the cap): ``(B, n)``."""
        return self.query(q).distance_gradient

    def query(self, q: Tensor) -> FieldQuery:
        """``FieldQuery(phi, distance, gradient, distance_gradient)`` in one pass over the samples."""
        fast = self._compiled(q)
        if fast is not None:
            return fast
        if isinstance(q, torch.Tensor) and q.dtype in (torch.float64, torch.float32) \
                and not (q.requires_grad and torch.is_grad_enabled()) and not transforms_active():
            if q.dim() == 1:
                return single_query(self._plan(q.dtype, q.device), q)
            if q.dim() == 2 and q.shape[0] == 1:  # a batch of one (what field_batch hands over): the same path
                return FieldQuery(*(x.unsqueeze(0) for x in single_query(self._plan(q.dtype, q.device), q[0])))
        q, single, dtype = self._prepare(q)
        phi, grad, inv, grad2 = field_answer(self._plan(q.dtype, q.device), q, need_grad=True)
        assert grad is not None
        dg = inv.gradient(grad, grad2)
        return FieldQuery(*(self._out(x, single, dtype) for x in (phi, inv.distance, grad, dg)))

    def iterate_projection(self, q: Tensor, method: str, max_steps: int, tol: float,
                           max_step_length: float | None) -> FieldIteration | None:
        """The safeguarded iteration of :func:`~torch_manifold.projection.project` on this field in one compiled
        call (the optional field member of :mod:`torch_manifold.field`), for validated ``q: (B, n)`` in the working
        dtype; ``None`` where the compiled path does not serve ``q`` (the caller's torch loop is the reference)."""
        return compiled_iteration(self, q, method, max_steps, tol, max_step_length) if self._backend == "auto" else None

    def far(self, q: Tensor) -> Tensor:
        """Bool mask ``(B,)``: the distance is at the cap ``max_distance`` (the field does not locate the
        manifold from there; the distance gradient is zero)."""
        q, single, _ = self._prepare(q)
        d = field_answer(self._plan(q.dtype, q.device), q, need_grad=False)[2].distance
        return self._out(d >= float(self.max_distance), single, torch.bool)

    def contains(self, q: Tensor, threshold: float = 0.995) -> Tensor:
        """Paper's membership test ``phi(q) > threshold``: ``(B,)`` bool."""
        return self.forward(q) > threshold

    # ------------------------------------------------------------------ uncertainty and diagnostics
    def variance(self, q: Tensor, neighbours: int = 64) -> Tensor:
        """Posterior variance of the latent ``phi``: ``1 - k^T K^{-1} k``, ``(B,)`` in ``q``'s dtype.

        Exact fit: through the stored Cholesky factor (``O(N^2)`` per query). Sparse fit (no factor):
        conditioned on the ``neighbours`` nearest samples only (see :mod:`.diagnostics`)."""
        fast = compiled_variance(self, q, neighbours) if self._backend == "auto" else None
        if fast is not None:
            return fast
        q, single, dtype = self._prepare(q)
        self._plan(q.dtype, q.device)  # fitted and device checks
        return self._out(diagnostics.posterior_variance(self, q, neighbours), single, dtype)

    def distance_variance(self, q: Tensor, neighbours: int = 64) -> Tensor:
        """Variance of the (single-scale) distance by a regularised delta method, finite everywhere: ``(B,)``
        (see :func:`~torch_manifold.gp.diagnostics.distance_variance`)."""
        q, single, dtype = self._prepare(q)
        self._plan(q.dtype, q.device)
        return self._out(diagnostics.distance_variance(self, q, neighbours), single, dtype)

    def conditioning(self, exact_up_to: int = 3000) -> dict[str, Any]:
        """Eigenvalue report on ``K`` (see :func:`~torch_manifold.gp.diagnostics.conditioning`)."""
        return diagnostics.conditioning(self, exact_up_to)

    def extra_repr(self) -> str:
        return f"n={self.n}, samples={self.num_samples}, method={self.method!r}, noise={float(self.noise):.3g}"
