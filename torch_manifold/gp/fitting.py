"""The fit variants of :class:`~torch_manifold.gp.ManifoldGP`, returning plain data the module stores.

* :func:`read_samples` - the fit input: a ``(N, n)`` tensor or a ``ManifoldSamples``-like object (its
  ``settings["step"]`` feeds the length-scale rule, its ``settings["periodic"]`` the default kernel);
* :func:`choose_hyper_parameters` - length-scale and two-scale ratio (the rule of :mod:`.hyper`);
* :func:`fit_arrays` - exact (dense Cholesky), sparse (truncated-kernel PCG) or wrap mode (periodic images),
  each with the two-scale second fit when asked, as a :class:`FitResult`;
* :func:`fit_compiled` - the exact fit of a small sample set in machine code (:mod:`.compiled_field`), features
  and length-scale rule included: the twin of the torch exact fit.

Everything here runs in float64 on detached inputs: a fit never keeps an autograd graph.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import torch

from ..errors import ManifoldError, ManifoldTypeError
from ..validation import check_finite, check_positive
from . import compiled_field
from .dense import fit_dense, fit_dense_images
from .hyper import (
    LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP,
    PERIODIC_TWO_SCALE_RATIO,
    TWO_SCALE_LENGTHSCALE_PER_STEP,
    TWO_SCALE_RATIO,
    default_lengthscale,
)
from .kernels import SEKernel, periodic_images

Tensor = torch.Tensor

#: wrap mode keeps periodic images within this many length-scales of the +-pi faces.
WRAP_IMAGE_RADIUS_IN_LENGTHSCALES = 6.0

#: ``method="auto"`` switches to the sparse fit above this many samples (except in wrap mode).
AUTO_SPARSE_ABOVE = 4000

METHODS = ("exact", "sparse", "auto")


class FitInput(NamedTuple):
    """``q (N, n)`` float64 detached samples, the sampler's ``step`` and its ``periodic (n,)`` mask (or ``None``)."""

    q: Tensor
    step: float | None
    periodic: Tensor | None


class FitResult(NamedTuple):
    """What a fit produces: ``X (M, D)`` centred features (``M > N`` in wrap mode: the images follow the
    samples), ``center (D,)``, ``alpha (M,)`` per row, ``L (N, N)`` Cholesky factor (``(0, 0)`` when not
    kept), ``jitter``, ``alpha2 (M,)`` of the two-scale second field (``(0,)`` without), ``source (M,)``
    sample of each row (``(0,)`` outside wrap mode), the ``method`` used, an ``info`` dict and ``x_sq (M,)``, the
    rows' ``|x|^2`` where the fit computed them (``None``: the model does)."""

    X: Tensor
    center: Tensor
    alpha: Tensor
    L: Tensor
    jitter: float
    alpha2: Tensor
    source: Tensor
    method: str
    info: dict[str, Any]
    x_sq: Tensor | None = None


def _settings_mask(settings: dict, n: int) -> Tensor | None:
    mask = settings.get("periodic")
    if mask is None:
        return None
    if type(mask) is torch.Tensor and mask.dtype is torch.bool and mask.shape == (n,) and mask.is_cpu:
        return mask  # the sampler's own mask (a bool tensor has no autograd history)
    mask = torch.as_tensor(mask, dtype=torch.bool).detach().reshape(-1).cpu()
    if mask.numel() == 1 and n > 1:
        mask = mask.expand(n).clone()
    if mask.numel() != n:
        raise ManifoldError(
            f"samples.settings['periodic'] has {mask.numel()} entries but the samples have n = {n} joints"
        )
    return mask


def read_samples(samples_or_q: Any, only_free: bool = True) -> FitInput:
    """Duck-type a ``(N, n)`` tensor or an object with ``.q`` (and optional ``.settings`` with ``step``,
    ``periodic``) into a :class:`FitInput`; integer samples are converted, NaN/inf/empty refused.

    Samples traced with a collision checker carry ``.free (N,)``: with ``only_free`` (default) only the free
    ones are fitted, so the field's manifold is the free part of the solution set.
    """
    step, periodic = None, None
    settings: Any = {}
    if isinstance(samples_or_q, torch.Tensor):
        q = samples_or_q
    elif hasattr(samples_or_q, "q"):
        q = samples_or_q.q
        free = getattr(samples_or_q, "free", None)
        if only_free and isinstance(free, torch.Tensor) and isinstance(q, torch.Tensor):
            if not bool(free.any()):
                raise ManifoldError("every sample is in collision: there is no free manifold to fit "
                                    "(pass only_free=False to fit the whole solution set)")
            q = q[free]
        settings = getattr(samples_or_q, "settings", None) or {}
    else:
        raise ManifoldTypeError(
            f"expected a (N, n) tensor or samples with a .q attribute, got {type(samples_or_q).__name__}"
        )
    if not isinstance(q, torch.Tensor):
        raise ManifoldTypeError(f"samples .q must be a torch.Tensor, got {type(q).__name__}")
    if q.dim() != 2 or q.shape[1] < 1:
        raise ManifoldError(f"samples must have shape (N, n), got {tuple(q.shape)}")
    if q.shape[0] == 0:
        raise ManifoldError("cannot fit a GP to an empty sample set (N = 0)")
    check_finite(q, "samples")
    if isinstance(settings, dict):
        if settings.get("step") is not None:
            step = float(settings["step"])
        periodic = _settings_mask(settings, q.shape[1])
    plain = q.dtype is torch.float64 and not q.requires_grad  # detach and cast only what needs it
    return FitInput(q if plain else q.detach().to(torch.float64), step, periodic)


def choose_hyper_parameters(
    kernel: SEKernel, features: Tensor, step: float | None, lengthscale: float | None,
    scale_ratio: float | None, two_scale: bool,
) -> tuple[float, float]:
    """``(l, l_2 / l)``: the given values, or the rule of :mod:`.hyper` for this kernel and distance mode."""
    periodic = kernel.is_periodic
    if scale_ratio is None:
        scale_ratio = PERIODIC_TWO_SCALE_RATIO if periodic else TWO_SCALE_RATIO
    if lengthscale is not None:
        return check_positive(lengthscale, "lengthscale"), scale_ratio
    per_step = LENGTHSCALE_PER_STEP
    if two_scale:
        per_step = PERIODIC_TWO_SCALE_LENGTHSCALE_PER_STEP if periodic else TWO_SCALE_LENGTHSCALE_PER_STEP
    return default_lengthscale(features, step, per_step), scale_ratio


def resolve_method(method: str, count: int, wraps: bool) -> str:
    """``"exact"`` or ``"sparse"`` from the caller's ``method`` (``"auto"``: by sample count)."""
    if method not in METHODS:
        raise ManifoldError(f"method must be 'exact', 'sparse' or 'auto', got {method!r}")
    if method == "auto":
        return "sparse" if count > AUTO_SPARSE_ABOVE and not wraps else "exact"
    if wraps and method != "exact":
        raise ManifoldError("periodic_mode='wrap' supports method='exact' only; use periodic_mode='chordal' to scale")
    return method


def _no_factor(like: Tensor) -> Tensor:
    return torch.zeros(0, 0, dtype=torch.float64, device=like.device)


def _no_rows(like: Tensor, dtype: torch.dtype = torch.float64) -> Tensor:
    return torch.zeros(0, dtype=dtype, device=like.device)


def fit_exact(Xc: Tensor, center: Tensor, l: float, l2: float | None, noise: float, keep_factor: bool) -> FitResult:
    """Dense Cholesky fit of centred features ``Xc (N, D)`` (and of the second field with ``l2``)."""
    alpha, L, jitter = fit_dense(Xc, l, noise)
    alpha2 = fit_dense(Xc, l2, noise)[0] if l2 is not None else _no_rows(Xc)
    L = L if keep_factor else _no_factor(Xc)
    return FitResult(Xc, center, alpha, L, jitter, alpha2, _no_rows(Xc, torch.long), "exact", {})


def fit_sparse_arrays(
    Xc: Tensor, center: Tensor, l: float, l2: float | None, noise: float, **options: Any
) -> FitResult:
    """Truncated-kernel PCG fit (no factor kept); ``options`` go to :func:`~torch_manifold.gp.sparse.fit_sparse`."""
    from .sparse import fit_sparse

    alpha, jitter, info = fit_sparse(Xc, l, noise, **options)
    alpha2 = fit_sparse(Xc, l2, noise, **options)[0] if l2 is not None else _no_rows(Xc)
    return FitResult(Xc, center, alpha, _no_factor(Xc), jitter, alpha2, _no_rows(Xc, torch.long), "sparse", info)


def fit_wrap(
    kernel: SEKernel, features: Tensor, center: Tensor, l: float, l2: float | None, noise: float, keep_factor: bool
) -> FitResult:
    """Exact fit of the periodised kernel: the samples plus their images near the ``+-pi`` faces."""
    radius = WRAP_IMAGE_RADIUS_IN_LENGTHSCALES * (l if l2 is None else l2)
    images, source = periodic_images(features, kernel.periodic, radius)
    Xc, Gc = features - center, images - center
    alpha, L, jitter = fit_dense_images(Xc, Gc, source, l, noise)
    alpha2 = fit_dense_images(Xc, Gc, source, l2, noise)[0][source] if l2 is not None else _no_rows(Xc)
    L = L if keep_factor else _no_factor(Xc)
    info = {"images": int(images.shape[0] - features.shape[0])}
    return FitResult(Gc, center, alpha[source], L, jitter, alpha2, source, "exact", info)


def fit_arrays(
    kernel: SEKernel, features: Tensor, l: float, l2: float | None, noise: float, method: str,
    keep_factor: bool, **solver_options: Any,
) -> FitResult:
    """Fit ``features: (N, D)`` (float64, the kernel's feature map of the samples) with ``method``."""
    method = resolve_method(method, features.shape[0], kernel.wraps)
    if method == "exact" and solver_options:
        raise ManifoldTypeError(f"unexpected options for the exact fit: {sorted(solver_options)}")
    center = features.mean(0)
    if kernel.wraps:
        return fit_wrap(kernel, features, center, l, l2, noise, keep_factor)
    Xc = features - center
    if method == "exact":
        return fit_exact(Xc, center, l, l2, noise, keep_factor)
    return fit_sparse_arrays(Xc, center, l, l2, noise, **solver_options)


def fit_compiled(
    kernel: SEKernel, data: FitInput, lengthscale: float | None, scale_ratio: float | None, two_scale: bool,
    noise: float, keep_factor: bool,
) -> tuple[float, float, FitResult]:
    """``(l, l_2 / l, the exact fit)`` of CPU float64 samples through the compiled kernels (the caller checked
    :func:`~torch_manifold.gp.compiled_field.fits`): the length-scale rule (reading the features' median spacing only
    where neither ``lengthscale`` nor a step is given), then features and one or two dense fits in one call."""
    step, points = data.step, data.q  # points: read by the rule only without a step
    if step is None and lengthscale is None:
        points = compiled_field.fit_features(kernel, data.q)[0]
        step = compiled_field.spacing(points)
    l, ratio = choose_hyper_parameters(kernel, points, step, lengthscale, scale_ratio, two_scale)
    fit = compiled_field.fit_exact(kernel, data.q, l, l * ratio if two_scale else None, noise)
    L = fit.L if keep_factor else _no_factor(fit.X)
    result = FitResult(fit.X, fit.center, fit.alpha, L, fit.jitter, fit.alpha2, _no_rows(fit.X, torch.long), "exact",
                       {}, fit.x_sq)
    return l, ratio, result
