"""What the atlas stores at one pose and at one voxel, computed from the spec alone.

:func:`compute_chunk` ``(spec, index) -> {array name: numpy array}`` gives the rows of chunk ``index`` of every
per-pose and per-voxel array of the layout (:mod:`.layout`); every pose is its own sampler call with its own seed
(:func:`~.spec.pose_seed`), so the values do not depend on the chunking, the workers or the order.

At a pose (target ``p*``):

1. :func:`~torch_manifold.sample_manifold` traces up to ``max_components`` components (no guess reached the target:
   not reachable);
2. the proof: the sample of smallest residual, refined by :func:`~torch_manifold.projection.refine_to_task`,
   checked independently (``task.residual`` at the stored row at most ``proof_tol``, inside the enforced limits);
   a pose is reachable only with such a proof;
3. per component the length of its samples' polyline in path order (joint-space radians, wrapped joints the short
   way; a gap over ``3 step`` is not bridged; a closed loop gets its closing segment);
4. per criterion the best value and its configuration: the best of the proof and the samples (or with ``ascent``
   the optimum of :func:`~torch_manifold.redundancy.optimize_on_manifold` when it beats it);
5. up to ``n_spread`` samples in farthest-point order from the proof (warm starts).
"""
from __future__ import annotations

import warnings

import numpy as np
import torch

from ..errors import ManifoldError, UnreachableTargetError
from ..projection import refine_to_task
from ..redundancy import evaluate, optimize_on_manifold
from ..sampling import ManifoldSamples, sample_manifold
from .poses import targets_of
from .spec import AtlasSpec, pose_seed

Tensor = torch.Tensor


def compute_chunk(spec: AtlasSpec, index: int) -> dict[str, np.ndarray]:
    """Rows ``[start, stop)`` (:meth:`~.spec.AtlasSpec.chunk_range`) of every array, by name (:mod:`.layout`)."""
    start, stop = spec.chunk_range(index)
    Pc, O, n = stop - start, spec.orientations.shape[0], spec.task.n
    C, S = int(spec.settings["max_components"]), int(spec.settings["n_spread"])
    out = empty_rows(Pc, O, n, C, S, list(spec.criteria))
    targets = targets_of(spec.task, spec.positions[start:stop], spec.orientations)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # budget and conditioning notes of single poses are not the atlas's to show
        for i in range(Pc):
            for o in range(O):
                _pose(spec, targets[i, o], pose_seed(spec.seed, start + i, o), out, i, o)
    voxel_rows(out, list(spec.criteria))
    return out


def empty_rows(Pc: int, O: int, n: int, C: int, S: int, criteria: list[str]) -> dict[str, np.ndarray]:
    """Every per-pose array of a chunk at its fill value (NaN, 0, False)."""
    nan = np.nan
    out = {
        "reachable": np.zeros((Pc, O), dtype=bool),
        "residual": np.full((Pc, O), nan),
        "q": np.full((Pc, O, n), nan),
        "n_components": np.zeros((Pc, O), dtype=np.int16),
        "component_length": np.full((Pc, O, C), nan),
        "n_samples": np.zeros((Pc, O), dtype=np.int32),
        "n_spread": np.zeros((Pc, O), dtype=np.int16),
        "spread": np.full((Pc, O, S, n), nan),
    }
    for name in criteria:
        out[f"criteria/{name}/value"] = np.full((Pc, O), nan)
        out[f"criteria/{name}/q"] = np.full((Pc, O, n), nan)
    return out


def voxel_rows(out: dict[str, np.ndarray], criteria: list[str]) -> None:
    """The per-voxel measures of the chunk's positions from its per-pose rows (in place)."""
    reached = out["reachable"]
    count = reached.sum(axis=1)
    out["voxel/reachability"] = reached.mean(axis=1).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        comps = np.where(reached, out["n_components"], 0).sum(axis=1)
        out["voxel/components_mean"] = np.where(count > 0, comps / np.maximum(count, 1), np.nan)
        total = np.where(reached, np.nansum(out["component_length"], axis=2), 0.0).sum(axis=1)
        out["voxel/length_mean"] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    for name in criteria:
        v = out[f"criteria/{name}/value"]
        has = np.isfinite(v)
        k = has.sum(axis=1)
        out[f"criteria/{name}/voxel_mean"] = np.where(k > 0, np.where(has, v, 0.0).sum(axis=1) / np.maximum(k, 1),
                                                      np.nan)
        out[f"criteria/{name}/voxel_max"] = np.where(k > 0, np.where(has, v, -np.inf).max(axis=1), np.nan)


def _pose(spec: AtlasSpec, target: Tensor, seed: int, out: dict, i: int, o: int) -> None:
    task, st = spec.task, spec.settings
    try:
        samples = sample_manifold(task, target, step=float(st["step"]), tol=float(st["tol"]), seed=seed,
                                  n_guesses=int(st["n_guesses"]), max_components=int(st["max_components"]),
                                  n_component_guesses=int(st["n_component_guesses"]),
                                  max_steps=int(st["max_steps"]), on_budget="ignore")
    except UnreachableTargetError:
        return
    if len(samples) == 0:
        return
    proof = _proof(task, target, samples, float(st["proof_tol"]))
    if proof is None:
        return
    q_proof, residual = proof
    out["reachable"][i, o] = True
    out["residual"][i, o] = residual
    out["q"][i, o] = q_proof.numpy()
    out["n_samples"][i, o] = len(samples)
    periodic = _periodic(samples, task.n)
    lengths = component_lengths(samples, periodic, float(st["step"]))
    C = out["component_length"].shape[2]
    out["n_components"][i, o] = min(len(lengths), C)
    out["component_length"][i, o, :min(len(lengths), C)] = lengths[:C]
    spread = farthest_points(samples.q, q_proof, periodic, out["spread"].shape[2])
    out["n_spread"][i, o] = spread.shape[0]
    out["spread"][i, o, :spread.shape[0]] = spread.numpy()
    for name, criterion in spec.criteria.items():
        value, q = _best(task, target, criterion, samples, q_proof, bool(st["ascent"]), float(st["proof_tol"]))
        out[f"criteria/{name}/value"][i, o] = value
        out[f"criteria/{name}/q"][i, o] = q


def _proof(task, target: Tensor, samples: ManifoldSamples, proof_tol: float) -> tuple[Tensor, float] | None:
    """The refined best sample and its independently checked residual, or None when no row passes the check."""
    k = int(torch.argmin(samples.residual_norm))
    q0 = samples.q[k:k + 1].to(task.dtype)
    periodic = samples.settings.get("periodic")
    respect = samples.settings.get("respect_limits")
    ref = refine_to_task(task, target[None], q0, tol=1e-12, periodic=periodic, respect_limits=respect)
    for q in (ref.q, q0):
        r = float(task.residual(q, target[None]).norm(dim=-1)[0])
        if r <= proof_tol and _inside(task, q[0], respect):
            return q[0].detach().cpu().double(), r
    return None


def _inside(task, q: Tensor, respect_limits) -> bool:
    if not respect_limits:
        return bool(torch.isfinite(q).all())
    lo, hi = task.lower.to(q), task.upper.to(q)
    return bool(((q >= lo - 1e-9) & (q <= hi + 1e-9)).all())


def _periodic(samples: ManifoldSamples, n: int) -> np.ndarray:
    p = samples.settings.get("periodic")
    return np.zeros(n, dtype=bool) if p is None else np.asarray(torch.as_tensor(p).cpu(), dtype=bool).reshape(n)


def _diff(a: np.ndarray, b: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    d = a - b
    return np.where(periodic, (d + np.pi) % (2 * np.pi) - np.pi, d)


def component_lengths(samples: ManifoldSamples, periodic: np.ndarray, step: float) -> np.ndarray:
    """``(C,)`` polyline length (rad) of each component's samples in path order (module docstring, item 3)."""
    q = samples.q.detach().cpu().double().numpy()
    comp = samples.component.cpu().numpy()
    C = int(comp.max()) + 1 if comp.size else 0
    lengths = np.zeros(C)
    for c in range(C):
        rows = q[comp == c]
        if rows.shape[0] < 2:
            continue
        seg = np.linalg.norm(_diff(rows[1:], rows[:-1], periodic), axis=1)
        total = float(seg[seg <= 3 * step].sum())
        close = float(np.linalg.norm(_diff(rows[0], rows[-1], periodic)))
        if rows.shape[0] > 3 and close <= 3 * step:
            total += close
        lengths[c] = total
    return lengths


def farthest_points(q: Tensor, first: Tensor, periodic: np.ndarray, k: int) -> Tensor:
    """Up to ``k`` rows of ``q (N, n)`` in farthest-point order, starting from ``first (n,)`` (itself included)."""
    rows = np.concatenate([first.numpy()[None], q.detach().cpu().double().numpy()])
    picked = [0]
    dist = np.linalg.norm(_diff(rows, rows[0], periodic), axis=1)
    while len(picked) < min(k, rows.shape[0]):
        j = int(np.argmax(dist))
        if dist[j] <= 1e-9:
            break
        picked.append(j)
        dist = np.minimum(dist, np.linalg.norm(_diff(rows, rows[j], periodic), axis=1))
    return torch.from_numpy(rows[picked])


def _best(task, target: Tensor, criterion, samples: ManifoldSamples, q_proof: Tensor, ascent: bool,
          proof_tol: float) -> tuple[float, np.ndarray]:
    """The criterion's best value over the proof and the exact samples (or the ascent's optimum when better) and
    its configuration."""
    q = torch.cat([q_proof[None].to(task.dtype), samples.q.to(task.dtype)])
    exact = torch.cat([torch.ones(1, dtype=torch.bool), samples.residual_norm.cpu() <= proof_tol])
    try:
        value = evaluate(criterion, q, "the atlas samples").detach()
    except ManifoldError:
        return float("nan"), np.full(task.n, np.nan)
    value = torch.where(exact, value, torch.full_like(value, -float("inf")))
    k = int(torch.argmax(value))
    best_v, best_q = float(value[k]), q[k].detach().cpu().double().numpy()
    if ascent:
        opt = optimize_on_manifold(task, target, criterion, samples=samples, success_tol=proof_tol)
        if bool(opt.success) and float(opt.value) > best_v:
            best_v, best_q = float(opt.value), opt.q.detach().cpu().double().numpy()
    return best_v, best_q


__all__ = ["compute_chunk", "empty_rows", "voxel_rows", "component_lengths", "farthest_points"]
