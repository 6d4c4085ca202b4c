"""What the atlas stores at one pose and at one voxel, computed from the spec alone.

:func:`compute_chunk` ``(spec, index) -> {array name: numpy array}`` gives the rows of chunk ``index`` of every
per-pose and per-voxel array of the layout (:mod:`.layout`); the chunk's poses are computed in batches, but every
pose draws its guesses from its own seed (:func:`~.spec.pose_seed`) and every solver in the batch works row by row,
so the values do not depend on the chunking, the workers or the order.

At a pose (target ``p*``):

1. :func:`~.search.chunk_manifolds` (the component search of :func:`~torch_manifold.sample_manifold`, batched over
   the chunk) traces up to ``max_components`` components (no guess reached the target: not reachable);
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

from ..errors import ManifoldError
from ..projection import refine_to_task
from ..redundancy import evaluate, optimize_on_manifold
from ..sampling import ManifoldSamples
from .bound import reach_bound
from .poses import needs_orientation, targets_of
from .search import chunk_manifolds
from .spec import AtlasSpec, pose_seed

Tensor = torch.Tensor


def compute_chunk(spec: AtlasSpec, index: int) -> dict[str, np.ndarray]:
    """Rows ``[start, stop)`` (:meth:`~.spec.AtlasSpec.chunk_range`) of every array, by name (:mod:`.layout`).

    The chunk's poses are searched and traced together (:func:`~.search.chunk_manifolds`), their proofs refined
    and checked in one batch and each criterion evaluated once over all their samples; every row's value is
    computed from its own pose's guesses alone (row-independent solvers), so it does not depend on the chunking.
    """
    start, stop = spec.chunk_range(index)
    Pc, O, n = stop - start, spec.orientations.shape[0], spec.task.n
    C, S = int(spec.settings["max_components"]), int(spec.settings["n_spread"])
    out = empty_rows(Pc, O, n, C, S, list(spec.criteria))
    targets = targets_of(spec.task, spec.positions[start:stop], spec.orientations).reshape(Pc * O, -1)
    seeds = [pose_seed(spec.seed, start + i, o) for i in range(Pc) for o in range(O)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # budget and conditioning notes of single poses are not the atlas's to show
        found = _search(spec, targets, seeds, start, stop)
        proofs = _proofs(spec.task, targets, found, float(spec.settings["proof_tol"]))
        kept = [k for k in range(Pc * O) if proofs[k] is not None]
        for k in kept:
            _pose(spec, found[k], proofs[k], out, k // O, k % O)  # type: ignore[arg-type]
        _criteria(spec, targets, found, proofs, kept, out, O)
    voxel_rows(out, list(spec.criteria))
    return out


def _search(spec: AtlasSpec, targets: Tensor, seeds: list[int], start: int, stop: int) -> list:
    """:func:`~.search.chunk_manifolds` of the poses that :func:`~.bound.reach_bound` does not rule out (None for
    those it does: they are not reachable, and their own search would have found nothing)."""
    bound = reach_bound(spec.task) if needs_orientation(spec.task) else None
    if bound is None:
        return chunk_manifolds(spec.task, targets, seeds, spec.settings)
    O = spec.orientations.shape[0]
    pos = np.repeat(spec.positions[start:stop], O, axis=0)
    rot = np.tile(spec.orientations, (stop - start, 1, 1))
    keep = np.flatnonzero(~bound.unreachable(pos, rot))
    found: list = [None] * targets.shape[0]
    if keep.size:
        got = chunk_manifolds(spec.task, targets[torch.as_tensor(keep)], [seeds[k] for k in keep], spec.settings)
        for k, g in zip(keep.tolist(), got):
            found[k] = g
    return found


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


def _pose(spec: AtlasSpec, samples: ManifoldSamples, proof: tuple[Tensor, float], out: dict, i: int,
          o: int) -> None:
    st = spec.settings
    q_proof, residual = proof
    out["reachable"][i, o] = True
    out["residual"][i, o] = residual
    out["q"][i, o] = q_proof.numpy()
    out["n_samples"][i, o] = len(samples)
    periodic = _periodic(samples, spec.task.n)
    lengths = component_lengths(samples, periodic, float(st["step"]))
    C = out["component_length"].shape[2]
    out["n_components"][i, o] = min(len(lengths), C)
    out["component_length"][i, o, :min(len(lengths), C)] = lengths[:C]
    spread = farthest_points(samples.q, q_proof, periodic, out["spread"].shape[2])
    out["n_spread"][i, o] = spread.shape[0]
    out["spread"][i, o, :spread.shape[0]] = spread.numpy()


def _proofs(task, targets: Tensor, found: list, proof_tol: float) -> list[tuple[Tensor, float] | None]:
    """Per pose the refined best sample and its independently checked residual, or None when no row passes the
    check (refined and checked in one batch over the chunk's reached poses; the refinement is row by row)."""
    out: list[tuple[Tensor, float] | None] = [None] * len(found)
    rows = [k for k, s in enumerate(found) if s is not None and len(s) > 0]
    if not rows:
        return out
    settings = found[rows[0]].settings
    periodic, respect = settings.get("periodic"), settings.get("respect_limits")
    q0 = torch.stack([found[k].q[int(torch.argmin(found[k].residual_norm))] for k in rows]).to(task.dtype)
    t = targets[rows]
    ref = refine_to_task(task, t, q0, tol=1e-12, periodic=periodic, respect_limits=respect)
    checks = []
    for q in (ref.q, q0):
        r = task.residual(q, t).norm(dim=-1).detach()
        checks.append((q.detach(), r, _inside_rows(task, q.detach(), respect)))
    for j, k in enumerate(rows):
        for q, r, inside in checks:
            if float(r[j]) <= proof_tol and bool(inside[j]):
                out[k] = (q[j].cpu().double(), float(r[j]))
                break
    return out


def _inside_rows(task, q: Tensor, respect_limits) -> Tensor:
    finite = torch.isfinite(q).all(-1)
    if not respect_limits:
        return finite
    lo, hi = task.lower.to(q), task.upper.to(q)
    return finite & ((q >= lo - 1e-9) & (q <= hi + 1e-9)).all(-1)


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
    wrap = bool(periodic.any())

    def sq(j: int) -> np.ndarray:  # squared distances to row j (the order of the distances, without the roots)
        d = _diff(rows, rows[j], periodic) if wrap else rows - rows[j]
        return np.einsum("ij,ij->i", d, d)

    picked = [0]
    dist = sq(0)
    while len(picked) < min(k, rows.shape[0]):
        j = int(np.argmax(dist))
        if dist[j] <= 1e-18:
            break
        picked.append(j)
        dist = np.minimum(dist, sq(j))
    return torch.from_numpy(rows[picked])


def _criteria(spec: AtlasSpec, targets: Tensor, found: list, proofs: list, kept: list[int], out: dict,
              O: int) -> None:
    """Per criterion the best value over each kept pose's proof and exact samples (or the ascent's optimum when
    better) and its configuration; the criterion is evaluated once over all the chunk's rows."""
    if not kept or not spec.criteria:
        return
    task, st, tol = spec.task, spec.settings, float(spec.settings["proof_tol"])
    qs, exact, sizes = [], [], []
    for k in kept:
        s = found[k]
        qs.append(torch.cat([proofs[k][0][None].to(task.dtype), s.q.to(task.dtype)]))
        exact.append(torch.cat([torch.ones(1, dtype=torch.bool), s.residual_norm.cpu() <= tol]))
        sizes.append(qs[-1].shape[0])
    q_all, ok_all = torch.cat(qs), torch.cat(exact)
    for name, criterion in spec.criteria.items():
        try:
            value = evaluate(criterion, q_all, "the atlas samples").detach()
        except ManifoldError:
            continue  # the value and configuration stay NaN
        value = torch.where(ok_all, value, torch.full_like(value, -float("inf")))
        for k, v, q in zip(kept, torch.split(value, sizes), qs):
            j = int(torch.argmax(v))
            best_v, best_q = float(v[j]), q[j].detach().cpu().double().numpy()
            if bool(st["ascent"]):
                opt = optimize_on_manifold(task, targets[k], criterion, samples=found[k], success_tol=tol)
                if bool(opt.success) and float(opt.value) > best_v:
                    best_v, best_q = float(opt.value), opt.q.detach().cpu().double().numpy()
            out[f"criteria/{name}/value"][k // O, k % O] = best_v
            out[f"criteria/{name}/q"][k // O, k % O] = best_q


__all__ = ["compute_chunk", "empty_rows", "voxel_rows", "component_lengths", "farthest_points"]
