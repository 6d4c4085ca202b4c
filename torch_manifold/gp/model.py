"""``ManifoldGP``: the shifted GP implicit surface of a solution manifold (paper Sec. III-B).

``phi(q) ~ GP(1, k)`` with the SE kernel, observations ``y = 1`` at the samples ``X``:
``K = k(X, X) + sigma^2 I``, ``alpha = K^{-1} y``, ``phi(q) = k(X, q)^T alpha`` (no prior mean is
subtracted from ``y``: that would make ``alpha = 0``). ``phi ~ 1`` on the manifold and ``-> 0`` far away;
the distance is the kernel inversion of Le Gentil et al. (GPDF): ``d = sqrt(max(0, -2 l^2 log phi))``.

Two-scale distance (option ``distance="two_scale"``). Near a curved manifold the SE sum is
``phi ~ exp(-d^2 / (2 l^2)) * c(q)`` where the curvature factor ``c`` (e.g. ``(1 + kappa d cos theta)^(-1/2)``
for a curve) does not depend on ``l``; the single-scale inversion therefore has a bias ``~ l^2 kappa / 2``.
A second field ``phi_2`` with length-scale ``l_2 = scale_ratio * l`` on the same samples cancels ``c``:
``d^2 = -2 (log phi - log phi_2) / (1 / l^2 - 1 / l_2^2)``. ``phi``, ``gradient`` and ``variance`` stay the
paper's (length-scale ``l``); only ``distance`` and its gradient change. Costs a second fit and query pass.
The derivation assumes one sheet of the manifold within ``~ 2 l_2`` of the query; where two sheets come
close (e.g. a loop nearly closing across the ``+-pi`` seam under a periodic kernel) it gains little.

Guards (never NaN):

* ``phi >= 1`` gives ``d = 0`` and a zero distance gradient (the sub-gradient at the manifold);
* ``phi <= phi_floor = exp(-max_distance^2 / (2 l^2))`` (far field, or a negative lobe of ``alpha``)
  gives ``d = max_distance`` (default ``8 l``), zero distance gradient and ``gp.far(q)`` is ``True``.

Batching: ``q: (B, n)`` or ``(n,)``; queries run in ``q``'s floating dtype (float32 queries of the float64
fit are fine) and are chunked so that no more than ``chunk_elements`` kernel entries exist at once.
From ``LOCAL_QUERY_MIN_SAMPLES`` samples on, batched queries go through a k-d leaf index and only meet
samples within ``max_distance + 2 l`` (exact to round-off up to the cap). float32 queries carry an absolute
gradient error ``~ eps_32 |x| / l^2`` (the ``x.q`` expansion), so their distance gradient is noisy where
``d <~ 1e-3 l``; use float64 queries when that matters.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from ..errors import ManifoldError, ManifoldTypeError, NotFittedError
from ..field import FieldQuery
from ..validation import as_batch, check_finite, check_positive
from .dense import _folded_kernel, fit_dense, fit_dense_images, kernel_matrix
from .field import FieldConstants, FieldFunction, make_constants, phi_and_grad
from .hyper import (
    DEFAULT_NOISE,
    LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_RATIO,
    TWO_SCALE_LENGTHSCALE_PER_STEP,
    TWO_SCALE_RATIO,
    default_lengthscale,
)
from .kernels import SEKernel, periodic_images, squared_distance

Tensor = torch.Tensor

#: sample count from which batched queries use the k-d leaf index (exact to round-off up to the cap).
LOCAL_QUERY_MIN_SAMPLES = 1024

#: wrap mode keeps periodic images within this many length-scales of the +-pi faces.
WRAP_IMAGE_RADIUS_IN_LENGTHSCALES = 6.0

#: default cap of the distance, in length-scales (phi floor exp(-32) ~ 1.3e-14, representable in float32).
MAX_DISTANCE_IN_LENGTHSCALES = 8.0


def _samples_to_q(samples_or_q: Any) -> tuple[Tensor, float | None]:
    """Duck-type a ``(N, n)`` tensor or an object with ``.q`` (and optional ``.settings['step']``)."""
    step = None
    if isinstance(samples_or_q, torch.Tensor):
        q = samples_or_q
    elif hasattr(samples_or_q, "q"):
        q = samples_or_q.q
        settings = getattr(samples_or_q, "settings", None) or {}
        if isinstance(settings, dict) and settings.get("step") is not None:
            step = float(settings["step"])
    else:
        raise ManifoldTypeError(f"expected a (N, n) tensor or samples with a .q attribute, got {type(samples_or_q).__name__}")
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"samples .q must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() != 2 or q.shape[1] < 1:
        raise ManifoldError(f"samples must have shape (N, n), got {tuple(q.shape)}")
    if q.shape[0] == 0:
        raise ManifoldError("cannot fit a GP to an empty sample set (N = 0)")
    check_finite(q, "samples")
    return q.to(torch.float64), step


class ManifoldGP(nn.Module):
    """GP implicit surface with value, gradient, distance and variance queries.

    Build with :meth:`fit`. Buffers (all follow ``.to()`` and ``state_dict``): ``X (N, D)`` centred
    kernel features of the samples, ``center (D,)``, ``x_sq (N,)``, ``alpha (N,)``, ``L (N, N)`` (lower
    Cholesky factor of ``K``; empty ``(0, 0)`` for the scalable fit), ``noise``, ``jitter``,
    ``max_distance`` (0-d). ``kernel`` holds ``lengthscale`` and the ``periodic`` mask.

    Args:
        n: configuration dimension.
        lengthscale, noise: kernel length-scale ``l`` and noise variance ``sigma^2``.
        periodic: ``None`` (Euclidean kernel, as in the paper), ``True`` or an ``(n,)`` mask of joints that use
            the smooth chordal difference ``2 sin(dq / 2)`` (see :mod:`torch_manifold.gp.kernels`).
        max_distance: distance cap (default ``8 l``).
        chunk_elements: most kernel entries held at once by a query (memory budget).
    """

    def __init__(
        self,
        n: int,
        lengthscale: float = 1.0,
        noise: float = DEFAULT_NOISE,
        periodic: bool | Tensor | None = None,
        max_distance: float | None = None,
        chunk_elements: int = 1 << 17,
        scale_ratio: float | None = None,
        periodic_mode: str = "chordal",
    ) -> None:
        super().__init__()
        self.kernel = SEKernel(n, lengthscale, periodic, periodic_mode)
        noise = check_positive(noise, "noise")
        l = float(self.kernel.lengthscale)
        cap = MAX_DISTANCE_IN_LENGTHSCALES * l if max_distance is None else check_positive(max_distance, "max_distance")
        D = self.kernel.feature_dim
        f64 = torch.float64
        self.register_buffer("X", torch.zeros(0, D, dtype=f64))
        self.register_buffer("center", torch.zeros(D, dtype=f64))
        self.register_buffer("x_sq", torch.zeros(0, dtype=f64))
        self.register_buffer("alpha", torch.zeros(0, dtype=f64))
        self.register_buffer("L", torch.zeros(0, 0, dtype=f64))
        self.register_buffer("noise", torch.tensor(noise, dtype=f64))
        self.register_buffer("jitter", torch.tensor(0.0, dtype=f64))
        self.register_buffer("max_distance", torch.tensor(cap, dtype=f64))
        ratio = 0.0 if scale_ratio is None else check_positive(scale_ratio, "scale_ratio")
        if scale_ratio is not None and ratio <= 1.0:
            raise ManifoldError(f"scale_ratio must be > 1 (second length-scale larger), got {scale_ratio!r}")
        self.register_buffer("scale_ratio", torch.tensor(ratio, dtype=f64))
        self.register_buffer("alpha2", torch.zeros(0, dtype=f64))
        # wrap mode: X holds the samples followed by their periodic images; source maps rows to samples
        self.register_buffer("source", torch.zeros(0, dtype=torch.long))
        self.chunk_elements = int(chunk_elements)
        #: batched queries visit only samples near each query group (for N >= LOCAL_QUERY_MIN_SAMPLES)
        self.local_queries = True
        self.method = "unfitted"
        self.fit_info: dict[str, Any] = {}
        self._cache: dict[tuple, FieldConstants] = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def fit(
        cls,
        samples_or_q: Any,
        lengthscale: float | None = None,
        noise: float | None = None,
        periodic: bool | Tensor | None = None,
        method: str = "exact",
        max_distance: float | None = None,
        chunk_elements: int = 1 << 17,
        distance: str = "paper",
        scale_ratio: float | None = None,
        keep_factor: bool = True,
        periodic_mode: str = "chordal",
        **solver_options: Any,
    ) -> "ManifoldGP":
        """Fit the GP to samples on the manifold.

        Args:
            samples_or_q: ``(N, n)`` tensor or a ``ManifoldSamples``-like object with ``.q (N, n)``
                (its ``settings["step"]`` feeds the default length-scale rule).
            lengthscale: ``l``; default :func:`~torch_manifold.gp.hyper.default_lengthscale` (``~ step``).
            noise: ``sigma^2``; default :data:`~torch_manifold.gp.hyper.DEFAULT_NOISE`.
            periodic: see the class docstring.
            method: ``"exact"`` (dense Cholesky, the paper's model), ``"sparse"`` (truncated-kernel
                preconditioned CG, see :mod:`torch_manifold.gp.sparse`) or ``"auto"`` (sparse above 4000 samples,
                except in wrap mode).
            distance: ``"paper"`` (single-scale kernel inversion) or ``"two_scale"`` (curvature-corrected,
                see the module docstring; default length-scale rule ``TWO_SCALE_LENGTHSCALE_PER_STEP * step``).
            scale_ratio: ``l_2 / l`` of the two-scale distance (default :data:`~torch_manifold.gp.hyper.TWO_SCALE_RATIO`,
                or ``PERIODIC_TWO_SCALE_RATIO`` with a periodic kernel).
            periodic_mode: ``"chordal"`` (smooth ``2 sin(dq / 2)`` difference) or ``"wrap"`` (periodised SE
                kernel through ghost images of the samples near the ``+-pi`` faces: geodesic torus distance;
                exact fit only; see :mod:`torch_manifold.gp.kernels`).
            keep_factor: keep the exact fit's ``(N, N)`` Cholesky factor as a buffer (exact variance); with
                ``False`` the factor is dropped (``N^2`` memory and state-dict size saved) and ``variance`` is local.
            solver_options: passed to the sparse solver (``cutoff``, ``tol``, ``max_iter``, ``cell_size``).

        Returns:
            the fitted module (float64 buffers on the samples' device); ``gp.fit_info`` holds timings/solver info.
        """
        q, step = _samples_to_q(samples_or_q)
        n = q.shape[1]
        if distance not in ("paper", "two_scale"):
            raise ManifoldError(f"distance must be 'paper' or 'two_scale', got {distance!r}")
        two = distance == "two_scale"
        kernel = SEKernel(n, 1.0, periodic, periodic_mode)
        feats = kernel.features(q)
        periodic_kernel = kernel.is_periodic
        if scale_ratio is None:
            scale_ratio = PERIODIC_TWO_SCALE_RATIO if periodic_kernel else TWO_SCALE_RATIO
        if lengthscale is None:
            per_step = LENGTHSCALE_PER_STEP
            if two:
                per_step = PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP if periodic_kernel else TWO_SCALE_LENGTHSCALE_PER_STEP
            l = default_lengthscale(feats, step, per_step)
        else:
            l = check_positive(lengthscale, "lengthscale")
        s2 = DEFAULT_NOISE if noise is None else check_positive(noise, "noise")
        gp = cls(n, l, s2, periodic, max_distance, chunk_elements, scale_ratio if two else None, periodic_mode)
        if q.device.type != "cpu":
            gp = gp.to(q.device)
        if method == "auto":
            method = "sparse" if q.shape[0] > 4000 and not kernel.wraps else "exact"
        center = feats.mean(0)
        Xc = feats - center
        if kernel.wraps:
            if method != "exact":
                raise ManifoldError("periodic_mode='wrap' supports method='exact' only; use periodic_mode='chordal' to scale")
            radius = WRAP_IMAGE_RADIUS_IN_LENGTHSCALES * l * (scale_ratio if two else 1.0)
            images, source = periodic_images(feats, kernel.periodic, radius)
            Gc = images - center
            alpha, L, jitter = fit_dense_images(Xc, Gc, source, l, s2)
            alpha2 = fit_dense_images(Xc, Gc, source, l * scale_ratio, s2)[0] if two else None
            if not keep_factor:
                L = torch.zeros(0, 0, dtype=torch.float64, device=q.device)
            gp._set_data(Gc, center, alpha[source], L, jitter, method)
            gp.source = source
            if alpha2 is not None:
                gp.alpha2 = alpha2[source]
            gp.fit_info = {"images": int(images.shape[0] - feats.shape[0])}
            return gp
        if method == "exact":
            if solver_options:
                raise ManifoldTypeError(f"unexpected options for the exact fit: {sorted(solver_options)}")
            alpha, L, jitter = fit_dense(Xc, l, s2)
            alpha2 = fit_dense(Xc, l * scale_ratio, s2)[0] if two else None
            info: dict[str, Any] = {}
        elif method == "sparse":
            from .sparse import fit_sparse

            alpha, jitter, info = fit_sparse(Xc, l, s2, **solver_options)
            alpha2 = fit_sparse(Xc, l * scale_ratio, s2, **solver_options)[0] if two else None
            L = torch.zeros(0, 0, dtype=torch.float64, device=q.device)
        else:
            raise ManifoldError(f"method must be 'exact', 'sparse' or 'auto', got {method!r}")
        if not keep_factor:
            L = torch.zeros(0, 0, dtype=torch.float64, device=q.device)
        gp._set_data(Xc, center, alpha, L, jitter, method)
        if alpha2 is not None:
            gp.alpha2 = alpha2
        gp.fit_info = info
        return gp

    def _set_data(self, Xc: Tensor, center: Tensor, alpha: Tensor, L: Tensor, jitter: float, method: str) -> None:
        self.X = Xc.contiguous()
        self.center = center
        self.x_sq = (Xc * Xc).sum(-1)
        self.alpha = alpha
        self.L = L
        self.jitter = torch.tensor(float(jitter), dtype=self.X.dtype, device=self.X.device)
        self.method = method
        self._cache.clear()

    def get_extra_state(self) -> dict:
        return {"method": self.method, "chunk_elements": self.chunk_elements}

    def set_extra_state(self, state: dict) -> None:
        self.method = state.get("method", "exact")
        self.chunk_elements = int(state.get("chunk_elements", self.chunk_elements))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # torch hook
        # the sample buffers have data-dependent sizes: resize them before torch copies into them
        for name in ("X", "center", "x_sq", "alpha", "L", "alpha2", "source"):
            key = prefix + name
            if key in state_dict and state_dict[key].shape != getattr(self, name).shape:
                setattr(self, name, torch.empty_like(state_dict[key], dtype=getattr(self, name).dtype))
        self._cache.clear()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @classmethod
    def from_state_dict(cls, state_dict: dict) -> "ManifoldGP":
        """Rebuild a fitted module from ``gp.state_dict()`` (no samples needed)."""
        n = int(state_dict["kernel.periodic"].numel())
        ratio = float(state_dict.get("scale_ratio", 0.0))
        gp = cls(
            n,
            float(state_dict["kernel.lengthscale"]),
            float(state_dict["noise"]),
            state_dict["kernel.periodic"],
            scale_ratio=ratio if ratio > 0 else None,
            periodic_mode="wrap" if bool(state_dict.get("kernel.wrap", False)) else "chordal",
        )
        gp.load_state_dict(state_dict)
        return gp

    def _apply(self, fn, *args, **kwargs):
        self._cache = {}
        return super()._apply(fn, *args, **kwargs)

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Configuration dimension."""
        return self.kernel.n

    @property
    def lengthscale(self) -> float:
        return float(self.kernel.lengthscale)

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
    def is_fitted(self) -> bool:
        return self.X.shape[0] > 0

    # ------------------------------------------------------------------ internals
    def _constants(self, dtype: torch.dtype, device: torch.device, second: bool = False) -> FieldConstants:
        alpha = self.alpha2 if second else self.alpha
        key = (dtype, device, second, self.X.data_ptr(), alpha.data_ptr(), self.X._version, alpha._version)
        c = self._cache.get(key)
        if c is None:
            if not self.is_fitted:
                raise NotFittedError("ManifoldGP is not fitted: build it with ManifoldGP.fit(samples)")
            l = self.lengthscale * (float(self.scale_ratio) if second else 1.0)
            il2 = 1.0 / l**2
            chunk = max(1, self.chunk_elements // max(1, self.X.shape[0]))
            N = self.X.shape[0]
            local = None
            if self.local_queries and N >= LOCAL_QUERY_MIN_SAMPLES:
                local = float(self.max_distance) * (float(self.scale_ratio) if second else 1.0) + 2.0 * l
            c = make_constants(self.X, self.x_sq, alpha, il2, chunk, dtype, local)
            if c.X.device != device:
                c = FieldConstants(*[t.to(device) if isinstance(t, torch.Tensor) else t for t in c[:-1]],
                                   c.index.to(device) if c.index is not None else None)
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[key] = c
        return c

    def _prepare(self, q: Tensor) -> tuple[Tensor, bool]:
        q, single = as_batch(q, self.n)
        if not q.is_floating_point():
            q = q.to(self.X.dtype)
        return q, single

    def _features(self, q: Tensor, c: FieldConstants) -> Tensor:
        return self.kernel.features(q) - self.center.to(q.dtype)

    def _phi_grad(self, q: Tensor, need_grad: bool = True, second: bool = False) -> tuple[Tensor, Tensor | None]:
        """Validated ``q: (B, n)`` -> ``phi (B,)``, ``grad_q phi (B, n)``; autograd-aware."""
        c = self._constants(q.dtype, q.device, second)
        if torch.is_grad_enabled() and q.requires_grad:
            e = self._features(q, c)
            phi, ge = FieldFunction.apply(e, c)
        else:
            e = self._features(q, c)
            phi, ge = phi_and_grad(e, c, need_grad)
        if ge is None:
            return phi, None
        return phi, self.kernel.pullback(q, ge)

    def _distance(self, q: Tensor, need_grad: bool) -> tuple[Tensor, Tensor | None, Tensor, Tensor | None]:
        """``phi, grad phi, d, grad d`` for validated ``q``, in the configured distance mode."""
        phi, grad = self._phi_grad(q, need_grad)
        if not self.two_scale:
            return (phi, grad) + self._distance_terms(phi, grad)
        phi2, grad2 = self._phi_grad(q, need_grad, second=True)
        return (phi, grad) + self._two_scale_terms(phi, grad, phi2, grad2)

    def _two_scale_terms(self, phi, grad, phi2, grad2) -> tuple[Tensor, Tensor | None]:
        l = self.lengthscale
        l2 = l * float(self.scale_ratio)
        cap = float(self.max_distance)
        ok = (phi > math.exp(-0.5 * (cap / l) ** 2)) & (phi2 > math.exp(-0.5 * (cap / l2) ** 2))
        one = torch.ones_like(phi)
        p1, p2 = torch.where(ok, phi, one), torch.where(ok, phi2, one)
        inv_c = 1.0 / (1.0 / l**2 - 1.0 / l2**2)
        s = (torch.log(p2) - torch.log(p1)) * (2.0 * inv_c)
        pos = s > 0
        root = torch.sqrt(torch.where(pos, s, one))
        d = torch.where(pos, root, torch.zeros_like(s))
        capped = ~ok | (d > cap)
        d = torch.where(capped, torch.full_like(d, cap), d)
        if grad is None:
            return d, None
        live = (pos & ~capped).unsqueeze(-1)
        g = (grad2 / p2.unsqueeze(-1) - grad / p1.unsqueeze(-1)) * (inv_c / root).unsqueeze(-1)
        return d, torch.where(live, g, torch.zeros_like(g))

    def _distance_terms(self, phi: Tensor, grad: Tensor | None) -> tuple[Tensor, Tensor | None]:
        l = self.lengthscale
        cap = float(self.max_distance)
        floor = math.exp(-0.5 * (cap / l) ** 2)
        ok = phi > floor
        phic = torch.where(ok, phi, torch.ones_like(phi)).clamp(max=1.0)
        s = torch.log(phic) * (-2.0 * l * l)
        pos = s > 0
        root = torch.sqrt(torch.where(pos, s, torch.ones_like(s)))
        d = torch.where(pos, root, torch.zeros_like(s))
        d = torch.where(ok, d, torch.full_like(d, cap))
        if grad is None:
            return d, None
        scale = torch.where(ok & pos, (-l * l) / (phic * root), torch.zeros_like(s))
        return d, grad * scale.unsqueeze(-1)

    @staticmethod
    def _out(x: Tensor, single: bool) -> Tensor:
        return x[0] if single else x

    # ------------------------------------------------------------------ public queries
    def forward(self, q: Tensor) -> Tensor:
        """GP mean ``phi(q)``: ``(B, n) -> (B,)`` (``(n,) -> ()``)."""
        q, single = self._prepare(q)
        phi, _ = self._phi_grad(q, need_grad=False)
        return self._out(phi, single)

    def gradient(self, q: Tensor) -> Tensor:
        """Analytic ``grad phi(q)``: ``(B, n) -> (B, n)``."""
        q, single = self._prepare(q)
        return self._out(self._phi_grad(q)[1], single)

    def distance(self, q: Tensor) -> Tensor:
        """Distance ``d(q) = sqrt(max(0, -2 l^2 log phi))``, capped at ``max_distance``: ``(B,)``."""
        q, single = self._prepare(q)
        return self._out(self._distance(q, need_grad=False)[2], single)

    def distance_gradient(self, q: Tensor) -> Tensor:
        """``grad d(q) = -l^2 grad phi / (phi d)`` (0 on the manifold and in the far field): ``(B, n)``."""
        return self.query(q).distance_gradient

    def query(self, q: Tensor) -> FieldQuery:
        """``FieldQuery(phi, distance, gradient, distance_gradient)`` in one pass over the samples."""
        if isinstance(q, torch.Tensor) and (q.dim() == 1 or (q.dim() == 2 and q.shape[0] == 1)) \
                and q.is_floating_point() and not (q.requires_grad and torch.is_grad_enabled()):
            if q.dim() == 1:
                return self._query_single(q)
            return FieldQuery(*(x.unsqueeze(0) for x in self._query_single(q[0])))  # a batch of one: same path
        q, single = self._prepare(q)
        phi, grad, d, dg = self._distance(q, need_grad=True)
        if single:
            return FieldQuery(phi[0], d[0], grad[0], dg[0])
        return FieldQuery(phi, d, grad, dg)

    def _single_field(self, e: Tensor, c: FieldConstants) -> tuple[float, Tensor]:
        """``phi`` (float) and ``grad_e phi (D,)`` for one centred feature vector, minimal op count."""
        aug = torch.cat((e, (e @ e).reshape(1), e.new_ones(1)))
        k = torch.mv(c.lhs.t(), aug).clamp_(c.arg_min, 0.0).exp_()
        out = torch.mv(c.rhs.t(), k)
        phi = float(out[-1])
        return phi, torch.add(out[:-1], e, alpha=-c.il2 * phi)

    def _single_setup(self, dtype: torch.dtype, device: torch.device) -> tuple:
        """Python scalars and cast tensors the latency path needs, cached with the constants."""
        c = self._constants(dtype, device)
        key = ("single", dtype, device, id(c))
        hit = self._cache.get(key)
        if hit is None:
            l, cap = self.lengthscale, float(self.max_distance)
            two = self.two_scale
            l2 = l * float(self.scale_ratio) if two else l
            hit = (
                c,
                self._constants(dtype, device, True) if two else None,
                self.center.to(dtype),
                l,
                cap,
                math.exp(-0.5 * (cap / l) ** 2),
                math.exp(-0.5 * (cap / l2) ** 2),
                1.0 / (1.0 / l**2 - 1.0 / l2**2) if two else 0.0,
                self.kernel.is_periodic,
            )
            self._cache[key] = hit
        return hit

    def _query_single(self, q: Tensor) -> FieldQuery:
        """Latency path for one ``(n,)`` query without autograd: scalar math for the distance."""
        if q.shape[0] != self.n:
            raise ManifoldError(f"q must have {self.n} columns (configuration dimension), got shape {tuple(q.shape)}")
        if not math.isfinite(float(q.sum())):
            raise ManifoldError("q contains NaN or inf")
        c, c2, center, l, cap, floor1, floor2, inv_c, periodic = self._single_setup(q.dtype, q.device)
        if periodic:
            qb = q.unsqueeze(0)
            e = (self.kernel.features(qb) - center)[0]
        else:
            e = q - center
        phi, ge = self._single_field(e, c)
        grad = self.kernel.pullback(qb, ge.unsqueeze(0))[0] if periodic else ge
        if c2 is not None:
            phi2, ge2 = self._single_field(e, c2)
            s = 2.0 * inv_c * (math.log(phi2) - math.log(phi)) if phi > floor1 and phi2 > floor2 else -1.0
            if phi <= floor1 or phi2 <= floor2 or s > cap * cap:
                d, dg = cap, torch.zeros_like(grad)
            elif s <= 0:
                d, dg = 0.0, torch.zeros_like(grad)
            else:
                d = math.sqrt(s)
                grad2 = self.kernel.pullback(qb, ge2.unsqueeze(0))[0] if periodic else ge2
                dg = (grad2 / phi2 - grad / phi) * (inv_c / d)
        elif phi <= floor1:
            d, dg = cap, torch.zeros_like(grad)
        elif phi >= 1.0:
            d, dg = 0.0, torch.zeros_like(grad)
        else:
            d = math.sqrt(-2.0 * l * l * math.log(phi))
            dg = grad * (-l * l / (phi * d))
        return FieldQuery(torch.tensor(phi, dtype=q.dtype, device=q.device), torch.tensor(d, dtype=q.dtype, device=q.device), grad, dg)

    def far(self, q: Tensor) -> Tensor:
        """Bool mask ``(B,)``: ``phi <= phi_floor`` (distance capped at ``max_distance``)."""
        q, single = self._prepare(q)
        phi, _ = self._phi_grad(q, need_grad=False)
        floor = math.exp(-0.5 * (float(self.max_distance) / self.lengthscale) ** 2)
        return self._out(phi <= floor, single)

    def contains(self, q: Tensor, threshold: float = 0.995) -> Tensor:
        """Paper's membership test ``phi(q) > threshold``: ``(B,)`` bool."""
        return self.forward(q) > threshold

    # ------------------------------------------------------------------ uncertainty
    def variance(self, q: Tensor, neighbours: int = 64) -> Tensor:
        """Posterior variance of the latent ``phi``: ``1 - k^T K^{-1} k``, ``(B,)`` in ``q``'s dtype.

        Exact fit: through the stored Cholesky factor (``O(N^2)`` per query). Sparse fit (no factor):
        conditioned on the ``neighbours`` nearest samples only (an upper bound that is tight when the
        neighbours cover a few length-scales).
        """
        q, single = self._prepare(q)
        dtype = q.dtype
        qd = q.to(torch.float64)
        e = self.kernel.features(qd) - self.center
        l2 = self.lengthscale**2
        out = []
        chunk = max(1, self.chunk_elements // max(1, self.X.shape[0]))
        for s in range(0, e.shape[0], chunk):
            eb = e[s:s + chunk]
            k = torch.exp(squared_distance(eb, self.X, None, self.x_sq) * (-0.5 / l2))
            if self.source.numel():  # fold periodic images onto their samples
                k = torch.zeros(k.shape[0], self.num_samples, dtype=k.dtype, device=k.device).index_add_(1, self.source, k)
            if self.L.numel():
                v = torch.linalg.solve_triangular(self.L, k.transpose(0, 1), upper=False)
                out.append(1.0 - (v * v).sum(0))
            else:
                out.append(self._local_variance(eb, k, neighbours))
        var = torch.cat(out).clamp_min(0.0).to(dtype)
        return self._out(var, single)

    def _local_variance(self, e: Tensor, k: Tensor, m: int) -> Tensor:
        m = min(m, k.shape[1])
        kn, idx = k.topk(m, dim=-1)  # largest kernel values = nearest samples (b, m)
        Xn = self.X[: k.shape[1]][idx]  # (b, m, D); wrap mode: nearest-image distances below are approximate
        d2 = torch.cdist(Xn, Xn).square()
        Kn = torch.exp(d2 * (-0.5 / self.lengthscale**2))
        Kn = Kn + (float(self.noise) + float(self.jitter)) * torch.eye(m, dtype=Kn.dtype, device=Kn.device)
        Ln = torch.linalg.cholesky_ex(Kn)[0]
        v = torch.linalg.solve_triangular(Ln, kn.unsqueeze(-1), upper=False).squeeze(-1)
        return 1.0 - (v * v).sum(-1)

    def distance_variance(self, q: Tensor, neighbours: int = 64) -> Tensor:
        """Variance of ``d`` by a regularised delta method, finite everywhere: ``(B,)``.

        With ``v2 = (2 l^2 / phi)^2 var(phi)`` the delta-method variance of ``d^2``, returns
        ``v2 / (4 d^2 + 2 sqrt(v2))``: the usual ``var(d^2) / (4 d^2)`` away from the manifold, and
        ``~ sqrt(var(d^2)) / 2`` (the spread of ``sqrt`` of a zero-mean ``d^2``) on it.
        """
        q, single = self._prepare(q)
        var = self.variance(q, neighbours)
        phi, _, d, _ = self._distance(q, need_grad=False)
        floor = math.exp(-0.5 * (float(self.max_distance) / self.lengthscale) ** 2)
        phic = phi.clamp(min=floor, max=1.0)
        v2 = var * (2.0 * self.lengthscale**2 / phic) ** 2
        den = 4.0 * d * d + 2.0 * torch.sqrt(v2)
        out = torch.where(den > 0, v2 / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(den))
        return self._out(out, single)

    # ------------------------------------------------------------------ diagnostics
    def conditioning(self, exact_up_to: int = 3000) -> dict:
        """Report on ``K = k(X, X) + (sigma^2 + jitter) I``: ``cond``, ``lambda_min``, ``lambda_max``,
        ``jitter``, ``noise``, ``lengthscale``, ``n_samples``, ``method``. Eigenvalues are exact for
        ``N <= exact_up_to``, otherwise estimated by power / inverse-power iteration (``estimated=True``)."""
        if not self.is_fitted:
            raise NotFittedError("ManifoldGP is not fitted")
        N = self.num_samples
        s2 = float(self.noise) + float(self.jitter)
        if N > max(exact_up_to, 20000):
            K = None
        elif self.source.numel():
            K = _folded_kernel(self.X[:N], self.X, self.source, self.lengthscale, s2)
        else:
            K = kernel_matrix(self.X, self.lengthscale, s2)
        estimated = N > exact_up_to
        if K is None:
            raise RuntimeError(f"conditioning() builds K densely; N = {N} is too large")
        if not estimated:
            ev = torch.linalg.eigvalsh(K)
            lo, hi = float(ev[0]), float(ev[-1])
        else:
            g = torch.Generator(device="cpu").manual_seed(0)
            v = torch.randn(N, 1, generator=g, dtype=K.dtype).to(K.device)
            for _ in range(50):
                v = K @ v
                hi = float(v.norm())
                v = v / hi
            L = self.L if self.L.numel() else torch.linalg.cholesky_ex(K)[0]
            w = torch.randn(N, 1, generator=g, dtype=K.dtype).to(K.device)
            for _ in range(50):
                w = torch.cholesky_solve(w, L)
                inv = float(w.norm())
                w = w / inv
            lo = 1.0 / inv
        return {
            "cond": hi / lo,
            "lambda_min": lo,
            "lambda_max": hi,
            "jitter": float(self.jitter),
            "noise": float(self.noise),
            "lengthscale": self.lengthscale,
            "n_samples": N,
            "method": self.method,
            "estimated": estimated,
        }

    def extra_repr(self) -> str:
        return f"n={self.n}, samples={self.num_samples}, method={self.method!r}, noise={float(self.noise):.3g}"
