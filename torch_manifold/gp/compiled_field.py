"""The GP's small-batch path: fit and queries through the compiled kernels of :mod:`torch_manifold.compiled`.

For the sizes a single manifold has (up to :data:`COMPILED_MAX_SAMPLES` samples) and the batches a controller asks
(up to :data:`COMPILED_MAX_BATCH` rows), a torch query costs its ~20 tensor operations' dispatch (5-10 us each on
tiny tensors), not its arithmetic; the compiled kernels do the same sums in one call. :func:`compiled_field` turns a
float64 CPU :class:`~torch_manifold.gp.plan.QueryPlan` into the arrays the kernels read, :func:`query_rows` answers
a plain float64 batch with them, :func:`fit_exact` (with :func:`fit_features` and :func:`spacing` for the
median-spacing rule) is the exact fit's twin.

``backend="auto"`` (the model's default) takes this path where it serves the call: numba installed and on, a CPU
float64 model of at most :data:`COMPILED_MAX_SAMPLES` rows, a CPU float64 ``q`` without autograd history, outside
``torch.func`` transforms and forward-mode AD, of at most :data:`COMPILED_MAX_BATCH` rows; the exact fit with the
Euclidean or chordal kernel. ``backend="torch"`` always takes the torch path, the reference: the two agree to
round-off (``tests/test_gp_compiled.py``).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
import torch.autograd.forward_ad as forward_ad

from ..arrays import plain_float64
from ..errors import ManifoldError
from ..field import FieldIteration, FieldQuery
from ..jit import lazy_loop, numba_available
from .dense import JITTER_LADDER, MIN_PIVOT_SQ, jitter_warning
from .kernels import SEKernel

Tensor = torch.Tensor

#: most samples (rows of ``X``, images included) the compiled kernels serve; larger models use torch's BLAS.
COMPILED_MAX_SAMPLES = 512
#: most query rows the compiled query serves (a batch of many rows is cheap per row on torch's matmuls).
COMPILED_MAX_BATCH = 64
BACKENDS = ("auto", "torch")

_field_rows = lazy_loop("torch_manifold.compiled.gp_query", "field_rows")
_project_rows = lazy_loop("torch_manifold.compiled.gp_project", "project_rows")
_variance_rows = lazy_loop("torch_manifold.compiled.gp_query", "variance_rows")
#: the steps of :mod:`torch_manifold.projection.step` by their codes in :mod:`torch_manifold.compiled.gp_project`
STEP_CODES = {"mean_shift": 0, "field": 1, "gauss_newton": 2}
#: :data:`torch_manifold.projection.iterate.PHI_ROUND_OFF` (mean-shift's progress test), in float64 eps
PHI_ROUND_OFF = 256.0
_features_rows = lazy_loop("torch_manifold.compiled.gp_fit", "features_rows")
_median_spacing = lazy_loop("torch_manifold.compiled.gp_fit", "median_spacing")
_fit_samples = lazy_loop("torch_manifold.compiled.gp_fit", "fit_samples")
_LADDER = np.asarray(JITTER_LADDER, dtype=np.float64)
_EPS = float(np.finfo(np.float64).eps)
_PHI_ROUND_OFF = PHI_ROUND_OFF * _EPS


def check_backend(backend: str) -> str:
    """``backend`` if it is one of :data:`BACKENDS`, else :class:`ManifoldError`."""
    if backend not in BACKENDS:
        raise ManifoldError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return backend


class CompiledField(NamedTuple):
    """The arrays the kernels of :mod:`torch_manifold.compiled.gp_query` read (float64, C-contiguous): ``kind (n,)``
    per joint (0 Euclidean, 1 chordal, 2 wrapped), ``center (D,)``, per field ``data (N, D + 2)`` holding each
    sample's ``Xs = x / l^2``, ``bias = -|x|^2 / (2 l^2)`` and ``alpha`` (the second field's ``data2`` has 0 rows
    single-scale), the scalars in ``rule (RULE_SIZE,)`` (the inversion's rule, the feature clamp, each field's ``1 /
    l^2``, the exponent's floor, the kernel's length-scale for the mean-shift step, the distance below which a row is
    within the field's reach as :func:`~torch_manifold.projection.status.field_outcome` judges it, mean-shift's
    round-off), and for the exact variance the features ``X (N, D)`` and the fit's lower factor ``L (N, N)`` (``(0,
    0)`` without one, or in wrap mode)."""

    kind: np.ndarray
    center: np.ndarray
    data: np.ndarray
    data2: np.ndarray
    rule: np.ndarray
    X: np.ndarray
    L: np.ndarray


def joint_kinds(kernel: SEKernel) -> np.ndarray:
    """``(n,)`` int64 per joint: 0 Euclidean, 1 chordal periodic, 2 wrapped periodic (wrap mode)."""
    kinds = np.zeros(kernel.n, dtype=np.int64)
    if kernel.wraps:
        kinds[kernel.periodic.cpu().numpy()] = 2
    else:
        kinds[kernel._per_idx] = 1  # the kernel's own list of chordal joints (same package)
    return kinds


def compiled_field(plan: object, L: Tensor) -> CompiledField | None:
    """The compiled twin's arrays of a float64 CPU :class:`~torch_manifold.gp.plan.QueryPlan` and the model's factor
    ``L`` (``None`` where the plan is not one, or has more than :data:`COMPILED_MAX_SAMPLES` rows, or numba is
    off)."""
    c, c2 = plan.c, plan.c2  # type: ignore[attr-defined]
    if c.X.dtype != torch.float64 or not c.X.is_cpu or c.X.shape[0] > COMPILED_MAX_SAMPLES or not numba_available():
        return None
    factor = L.numpy().copy() if L.shape[0] == c.X.shape[0] else np.zeros((0, 0))  # no factor, or images
    rule = plan.rule  # type: ignore[attr-defined]
    two = rule.floor2 is not None
    values = [rule.cap, rule.scale, 0.5 * rule.floor, rule.floor2 if two else 0.0, 2.0 * rule.scale, -rule.scale,
              -2.0 * rule.scale, float(plan.bound), float(c.il2), 0.0 if c2 is None else float(c2.il2),  # type: ignore[attr-defined]
              float(c.arg_min), float(plan.kernel.lengthscale), rule.cap * (1.0 - 8.0 * _EPS), _PHI_ROUND_OFF]  # type: ignore[attr-defined]
    return CompiledField(joint_kinds(plan.kernel), plan.center.numpy().copy(), _field_data(c),  # type: ignore[attr-defined]
                         np.zeros((0, c.X.shape[1] + 2)) if c2 is None else _field_data(c2),
                         np.asarray(values, dtype=np.float64), c.X.numpy().copy(), factor)


def _field_data(c: Any) -> np.ndarray:
    """``(N, D + 2)``: the columns ``Xs``, ``bias``, ``alpha`` of one field's sample constants."""
    return np.ascontiguousarray(np.concatenate((c.Xs.numpy(), c.bias.numpy()[:, None], c.alpha.numpy()[:, None]), 1))


def serves(q: object) -> bool:
    """Whether the compiled query may answer ``q`` (a plain CPU float64 tensor of at most
    :data:`COMPILED_MAX_BATCH` rows, outside forward-mode AD): the model checks its own side."""
    return (type(q) is torch.Tensor and q.dtype is torch.float64 and q.dim() <= 2
            and (q.dim() == 1 or q.shape[0] <= COMPILED_MAX_BATCH) and plain_float64(q)
            and forward_ad._current_level < 0)


def query_rows(cf: CompiledField, q: Tensor) -> FieldQuery:
    """``FieldQuery`` of ``q: (B, n)`` or ``(n,)`` (a plain CPU float64 tensor of ``n`` columns) from the compiled
    kernel: fresh tensors, the batch dimension dropped for ``(n,)``; :class:`ManifoldError` for NaN or inf."""
    x = q.numpy()
    single = x.ndim == 1
    rows = np.ascontiguousarray(x.reshape(1, -1) if single else x)
    B, n = rows.shape
    values, grads = np.empty((2, B)), np.empty((2, B, n))  # phi, distance; gradient, distance gradient
    if not _field_rows()(rows, cf.kind, cf.center, cf.data, cf.data2, cf.rule, np.empty(2 * cf.center.shape[0] + n + 2),
                         values, grads):
        raise ManifoldError("q contains NaN or inf")
    t = torch.from_numpy
    if single:
        return FieldQuery(t(values[0, 0, ...]), t(values[1, 0, ...]), t(grads[0, 0]), t(grads[1, 0]))
    return FieldQuery(t(values[0]), t(values[1]), t(grads[0]), t(grads[1]))


def fits(kernel: SEKernel, count: int, method: str, backend: str) -> bool:
    """Whether the exact fit of ``count`` samples runs compiled: ``backend="auto"``, the exact method, the
    Euclidean or chordal kernel, at most :data:`COMPILED_MAX_SAMPLES` samples, numba on."""
    return (backend == "auto" and method in ("exact", "auto") and not kernel.wraps
            and 0 < count <= COMPILED_MAX_SAMPLES and numba_available())


def fit_features(kernel: SEKernel, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Centred features ``X (N, D)``, their mean ``center (D,)`` and ``|x|^2 (N,)`` of CPU float64 samples
    ``q (N, n)`` (the compiled twin of ``kernel.features(q) - mean``)."""
    N = q.shape[0]
    X, center, x_sq = np.empty((N, kernel.feature_dim)), np.empty(kernel.feature_dim), np.empty(N)
    _features_rows()(np.ascontiguousarray(q.numpy()), joint_kinds(kernel), X, center, x_sq)
    return torch.from_numpy(X), torch.from_numpy(center), torch.from_numpy(x_sq)


def spacing(X: Tensor) -> float:
    """The median nearest-neighbour spacing of ``X (N, D)`` (N at most :data:`COMPILED_MAX_SAMPLES`, so every row
    is a query: :func:`~torch_manifold.gp.hyper.median_spacing`'s twin)."""
    return float(_median_spacing()(X.numpy(), np.empty(X.shape[0])))


def _jitter(used: int) -> float:
    """The jitter of a :func:`~torch_manifold.compiled.gp_fit.fit_dense` index, with
    :func:`~torch_manifold.gp.dense.cholesky_with_jitter`'s warning and error."""
    if used >= len(JITTER_LADDER):
        raise RuntimeError(f"Cholesky of K failed even with jitter {JITTER_LADDER[-1]:g}; increase the noise")
    if used < 0:
        return 0.0
    jitter_warning("K", JITTER_LADDER[used], stacklevel=5)
    return JITTER_LADDER[used]


class CompiledFit(NamedTuple):
    """The exact fit's arrays (as tensors): centred features ``X (N, D)``, ``center (D,)``, ``x_sq (N,)``, the
    lower factor ``L (N, N)``, ``alpha (N,)``, ``alpha2 (N,)`` (``(0,)`` single-scale) and the jitter used."""

    X: Tensor
    center: Tensor
    x_sq: Tensor
    L: Tensor
    alpha: Tensor
    alpha2: Tensor
    jitter: float


def fit_exact(kernel: SEKernel, q: Tensor, lengthscale: float, second: float | None, noise: float) -> CompiledFit:
    """The compiled twin of the torch exact fit of CPU float64 samples ``q (N, n)``: features, then
    :func:`~torch_manifold.gp.dense.fit_dense` at ``lengthscale`` and, two-scale, at ``second`` (one call)."""
    N, D = q.shape[0], kernel.feature_dim
    X, center, x_sq, L, alpha = np.empty((N, D)), np.empty(D), np.empty(N), np.empty((N, N)), np.empty(N)
    two = second is not None
    L2, alpha2 = (np.empty((N, N)), np.empty(N)) if two else (np.empty((0, 0)), np.empty(0))
    l2 = 0.0 if second is None else float(second)
    used, used2 = _fit_samples()(np.ascontiguousarray(q.numpy()), joint_kinds(kernel), float(lengthscale), l2,
                                 float(noise), _LADDER, MIN_PIVOT_SQ, X, center, x_sq, L, alpha, L2, alpha2)
    jitter = _jitter(used)
    if two:
        _jitter(used2)
    return CompiledFit(torch.from_numpy(X), torch.from_numpy(center), torch.from_numpy(x_sq), torch.from_numpy(L),
                       torch.from_numpy(alpha), torch.from_numpy(alpha2), jitter)


def iterate_projection(cf: CompiledField, q: Tensor, method: str, max_steps: int, tol: float,
                       max_step_length: float | None) -> FieldIteration:
    """The projection iteration of ``q: (B, n)`` (a plain CPU float64 batch of ``n`` columns) on the compiled field,
    as a :class:`~torch_manifold.field.FieldIteration` of fresh tensors; :class:`ManifoldError` for NaN or inf."""
    x = np.ascontiguousarray(q.numpy())
    B, n = x.shape
    rows, values = np.empty((3, B, n)), np.empty((3, B))  # q, gradient, distance gradient; phi, distance, measure
    accepted, masks = np.empty(B, dtype=np.int64), np.empty((5, B), dtype=np.bool_)
    if not _project_rows()(x, cf.kind, cf.center, cf.data, cf.data2, cf.rule, STEP_CODES[method], int(max_steps),
                           float(tol), -1.0 if max_step_length is None else float(max_step_length),
                           np.empty(2 * cf.center.shape[0] + 5 * n + 2), rows, values, accepted, masks):
        raise ManifoldError("q contains NaN or inf")
    t = torch.from_numpy
    return FieldIteration(t(rows[0]), FieldQuery(t(values[0]), t(values[1]), t(rows[1]), t(rows[2])), t(values[2]),
                          t(accepted), t(masks[0]), t(masks[1]), t(masks[2]), t(masks[3]), t(masks[4]))


def compiled_answer(gp: Any, q: Any) -> FieldQuery | None:
    """The compiled answer of a model ``gp`` (``backend="auto"``) to ``q`` where this path serves it, else None:
    integer ``q`` in the model's dtype (as the torch path), then :func:`serves`, a compiled plan and ``n`` columns."""
    if type(q) is not torch.Tensor:
        return None
    if not q.is_floating_point() and not q.is_complex():
        q = q.to(gp.X.dtype)
    if not serves(q):
        return None
    cf = gp._plan(torch.float64, q.device).compiled
    if cf is None:
        return None
    if q.shape[-1] != gp.n:
        raise ManifoldError(f"q must have {gp.n} columns (configuration dimension), got shape {tuple(q.shape)}")
    return query_rows(cf, q)


def compiled_iteration(gp: Any, q: Tensor, method: str, max_steps: int, tol: float,
                       max_step_length: float | None) -> FieldIteration | None:
    """:func:`iterate_projection` on a model ``gp`` (``backend="auto"``) where the compiled path serves the
    validated ``q: (B, n)`` and ``method``, else None."""
    if method not in STEP_CODES or not serves(q) or q.dim() != 2:
        return None
    cf = gp._plan(torch.float64, q.device).compiled
    return None if cf is None else iterate_projection(cf, q, method, max_steps, tol, max_step_length)


def compiled_variance(gp: Any, q: Any, neighbours: int) -> Tensor | None:
    """The exact posterior variance ``(B,)`` (or 0-d for ``(n,)``) of a model ``gp`` at ``q`` through the compiled
    kernel where it serves (as :func:`compiled_answer`, and the fit kept its factor), else None."""
    if neighbours < 1:
        raise ManifoldError(f"neighbours must be >= 1, got {neighbours!r}")
    if type(q) is not torch.Tensor or not serves(q):
        return None
    cf = gp._plan(torch.float64, q.device).compiled
    if cf is None or cf.L.shape[0] == 0:
        return None
    if q.shape[-1] != gp.n:
        raise ManifoldError(f"q must have {gp.n} columns (configuration dimension), got shape {tuple(q.shape)}")
    x = q.numpy()
    rows = np.ascontiguousarray(x.reshape(1, -1) if x.ndim == 1 else x)
    out = np.empty(rows.shape[0])
    if not _variance_rows()(rows, cf.kind, cf.center, cf.rule, cf.X, cf.L, np.empty(cf.center.shape[0] + cf.X.shape[0]),
                            out):
        raise ManifoldError("q contains NaN or inf")
    return torch.from_numpy(out.reshape(()) if x.ndim == 1 else out)
