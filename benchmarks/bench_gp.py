"""GP implicit manifold: construction, query throughput, single-query latency, distance accuracy.

Tables (each with the paper's figure or an in-run baseline beside ours):

1. ``construction``: GP fit time (``exact_s``: the whole ``ManifoldGP.fit`` incl. module set-up;
   ``exact_core_s``: kernel matrix + Cholesky + alpha only, what the paper's figure times) for the paper's sample counts (Table II: 29-34 samples, 0.14 ms;
   Table III: 3532, 0.52 s; 8738, 6.41 s), exact dense Cholesky vs the scalable sparse fit
   (truncated-kernel PCG), measured in the same run, with the sparse fit's distance agreement to the
   exact model near the manifold (``max |d_sparse - d_exact|`` over queries with ``d < 0.25``).
   The 29-34 row uses the real Newton samples of the 3-link planar arm (beta = 0.5); the 3532 / 8738 rows
   use synthetic 2-D / 3-D manifolds in R^7 (smooth embeddings of a jittered parameter grid), since the
   Panda task families are the sampling benchmark's business. ``quick=False`` adds N = 1e5 (sparse only).
2. ``throughput``: ``gp.query`` (value + distance + gradient) queries/s at batch 1e4, float64 and
   float32 queries, paper and two-scale distance; baseline ``naive``: the paper's equations written
   directly (``cdist``, broadcast gradient, single-scale distance), same data, same run.
3. ``latency``: one ``(n,)`` query, ms, beside the paper's 0.04 ms projection step.
3b. ``small_batch``: the paper's single-manifold rows (the planar arm's 35 Newton samples at beta = 0.5, the Panda
   pose manifold's 29 at beta = 0.5, periodic): the whole ``ManifoldGP.fit``, one ``gp.query`` of a ``(1, n)`` batch
   and one ``project(gp, q[None], max_steps=1)``, on the compiled small-batch path (``backend="auto"``) against the
   torch path (``backend="torch"``) in the same run: A and B alternate, each the median over 41 repeats of a loop's
   mean, in wall and in this thread's CPU time (``*_cpu_ms``: a shared host's other processes inflate it less),
   ``cpu_iqr`` the compiled side's CPU interquartile range over its median (the noise); ``target_ms`` is issue 28's
   goal; ``query B=1e4`` is the throughput row (``auto`` sends it to the torch path, so the two should agree).
4. ``accuracy``: distance RMSE by true-distance band for the 3-link planar arm (links 0.3, 0.25, 0.2),
   target ``(0.1, -0.4)`` (hyper-parameter rules were tuned on another target, ``(0.35, 0.25)``), GP on the
   Newton samples at beta = 0.5 with the default rules; ground truth = distance to 2 x 20000 points of the
   manifold from closed-form IK (end-link angle sweep, both elbow branches), Euclidean in the wrapped box
   for the Euclidean kernel and wrapped (geodesic on the torus) for both periodic kernels (chordal and wrap). Queries: manifold points moved by
   a random direction times U(0, 0.6). Paper: 7.67e-3 (region not stated).

Usage: ``python benchmarks/bench_gp.py [--quick] [--threads N] [--sections construction,throughput,latency,accuracy]``
"""
from __future__ import annotations

import argparse
import math
import statistics
import time
import resource
import warnings

import torch

from torch_manifold import ManifoldGP, PlanarArm
from torch_manifold.gp.dense import fit_dense

try:  # run as a script (benchmarks/ on sys.path) or imported as benchmarks.bench_gp
    from paper import IN_TEXT, TABLE_II, TABLE_III
except ImportError:  # pragma: no cover
    from benchmarks.paper import IN_TEXT, TABLE_II, TABLE_III

F64 = torch.float64
LINKS = (0.3, 0.25, 0.2)
EVAL_TARGET = (0.1, -0.4)
BANDS = ((0.0, 0.1), (0.1, 0.25), (0.25, 0.5))


# ----------------------------------------------------------------------------- data
def _wrap(x: torch.Tensor) -> torch.Tensor:
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def planar_dense_manifold(target=EVAL_TARGET, count: int = 20000) -> torch.Tensor:
    """Closed-form IK of the 3-link arm over a sweep of the end-link angle, both elbows: ``(M, 3)``."""
    l1, l2, l3 = LINKS
    psi = torch.linspace(-math.pi, math.pi, count, dtype=F64)
    wrist = torch.stack((target[0] - l3 * torch.cos(psi), target[1] - l3 * torch.sin(psi)), -1)
    cos_elbow = (wrist.square().sum(-1) - l1**2 - l2**2) / (2 * l1 * l2)
    ok = cos_elbow.abs() <= 1
    psi, wrist, cos_elbow = psi[ok], wrist[ok], cos_elbow[ok]
    branches = []
    for sign in (1.0, -1.0):
        q2 = sign * torch.acos(cos_elbow)
        q1 = torch.atan2(wrist[:, 1], wrist[:, 0]) - torch.atan2(l2 * torch.sin(q2), l1 + l2 * torch.cos(q2))
        branches.append(_wrap(torch.stack((q1, q2, psi - q1 - q2), -1)))
    return torch.cat(branches)


def nearest_distance(q: torch.Tensor, points: torch.Tensor, periodic: bool) -> torch.Tensor:
    """``min_j |q_i - p_j|`` (wrapped differences if ``periodic``): ``(B,)``."""
    out = []
    for s in range(0, q.shape[0], 1024):
        diff = q[s:s + 1024, None, :] - points[None]
        if periodic:
            diff = _wrap(diff)
        out.append(diff.square().sum(-1).min(1).values.sqrt())
    return torch.cat(out)


def near_manifold_queries(points: torch.Tensor, count: int, radius: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    base = points[torch.randint(0, points.shape[0], (count,), generator=g)]
    dirs = torch.randn(count, points.shape[1], generator=g, dtype=F64)
    dirs = dirs / dirs.norm(dim=1, keepdim=True)
    return base + dirs * torch.rand(count, 1, generator=g, dtype=F64) * radius


_SAMPLES_CACHE: dict = {}


def planar_samples(target=EVAL_TARGET, step: float = 0.5):
    """Newton samples (cached per target/step)"""
    key = (tuple(target), step)
    if key not in _SAMPLES_CACHE:
        _SAMPLES_CACHE[key] = _planar_samples(target, step)
    return _SAMPLES_CACHE[key]


def _planar_samples(target, step):
    """Newton samples (the sampling helper's sampler) or, if unavailable, every ~step of arc length."""
    try:
        from torch_manifold.sampling import sample_manifold

        return sample_manifold(PlanarArm(LINKS), torch.tensor(target, dtype=F64), method="newton", step=step, seed=0)
    except ImportError:  # pragma: no cover - sampler not installed
        dense = planar_dense_manifold(target)
        seg = _wrap(dense[1:] - dense[:-1]).norm(dim=1)
        arc = torch.cat((seg.new_zeros(1), seg.cumsum(0)))
        return dense[torch.unique(torch.searchsorted(arc, torch.arange(0, float(arc[-1]), step, dtype=F64)))]


def synthetic_manifold(N: int, dim: int, spacing: float = 0.25, seed: int = 0) -> torch.Tensor:
    """``N`` points on a smooth ``dim``-D (2 or 3) manifold in R^7: a jittered grid of parameter
    spacing ``spacing`` mapped through a curved embedding: ``(N, 7)``."""
    g = torch.Generator().manual_seed(seed)
    side = math.ceil(N ** (1.0 / dim) * 1.05)
    axes = [torch.arange(side, dtype=F64) * spacing] * dim
    grid = torch.stack([a.reshape(-1) for a in torch.meshgrid(*axes, indexing="ij")], -1)
    grid = grid[torch.randperm(grid.shape[0], generator=g)[:N]]
    grid = grid + 0.2 * spacing * torch.randn(grid.shape, generator=g, dtype=F64)
    u, v = grid[:, 0], grid[:, 1]
    w = grid[:, 2] if dim == 3 else 0.5 * torch.sin(0.7 * u)
    X = torch.stack((u, v, w, 0.5 * torch.sin(u + v), 0.5 * torch.cos(v - w), 0.3 * torch.sin(2 * w), 0.4 * torch.sin(u) * torch.cos(w)), -1)
    return X - X.mean(0)


# ----------------------------------------------------------------------------- timing
def _median_seconds(fn, target_s: float, repeats: int) -> float:
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    iters = max(1, int(target_s / once))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(iters):
            fn()
        times.append((time.perf_counter() - t0) / iters)
    return statistics.median(times)


# ----------------------------------------------------------------------------- tables
def construction_rows(quick: bool) -> list[dict]:
    rows = []
    planar = planar_samples()
    paper_small = TABLE_II["planar3"]["gp_ms"] / 1e3
    cases = [("planar3 Newton beta=0.5", planar.q, planar, paper_small)]
    if quick:
        cases.append(("synthetic 2-D in R^7", synthetic_manifold(500, 2), None, None))
    else:
        cases += [
            ("synthetic 2-D in R^7 (line task size)", synthetic_manifold(3532, 2), None, TABLE_III["line"]["gp_s"]),
            ("synthetic 3-D in R^7 (rectangle size)", synthetic_manifold(8738, 3), None, TABLE_III["rectangle"]["gp_s"]),
        ]
    for name, X, fit_input, paper_s in cases:
        fit_input = X if fit_input is None else fit_input
        N = X.shape[0]
        repeats = 5 if N < 100 else (1 if quick else 3)  # median of repeats: the machine is shared
        t_exact = _median_seconds(lambda: ManifoldGP.fit(fit_input, periodic=False), 0.02 if quick else 0.2, repeats)
        exact = ManifoldGP.fit(fit_input, periodic=False)
        core = lambda: fit_dense(exact.X, exact.lengthscale, float(exact.noise))  # noqa: E731 - K, Cholesky, alpha only
        t_core = _median_seconds(core, 0.02 if quick else 0.2, repeats) if N < 1000 else None
        row = dict(case=name, N=N, lengthscale=exact.lengthscale, paper_s=paper_s, exact_s=t_exact, exact_core_s=t_core)
        if N >= 500:
            t_sparse = _median_seconds(lambda: ManifoldGP.fit(fit_input, method="sparse", periodic=False), 0.0, repeats)
            sparse = ManifoldGP.fit(fit_input, method="sparse", periodic=False)
            q = near_manifold_queries(X, 2000, 2 * exact.lengthscale, seed=1)
            de, ds = exact.distance(q), sparse.distance(q)
            near = de < 0.25
            row.update(
                sparse_s=t_sparse,
                speedup=t_exact / t_sparse,
                max_abs_dd=float((de - ds)[near].abs().max()),
                neighbours=sparse.fit_info["neighbours_per_sample"],
                cg_iter=sparse.fit_info["cg_iterations"],
            )
        rows.append(row)
    if not quick:
        X = synthetic_manifold(100_000, 3, spacing=0.25)
        rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # GB (Linux: KiB)
        t0 = time.perf_counter()
        big = ManifoldGP.fit(X, method="sparse")
        t_big = time.perf_counter() - t0
        rss_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
        rows.append(
            dict(case="synthetic 3-D in R^7, N = 1e5", N=X.shape[0], lengthscale=big.lengthscale, paper_s=None,
                 exact_s=None, sparse_s=t_big, neighbours=big.fit_info["neighbours_per_sample"],
                 cg_iter=big.fit_info["cg_iterations"], dense_K_GB=X.shape[0] ** 2 * 8 / 1e9,
                 note=f"nnz {big.fit_info['nnz']:.3g}; process peak RSS {rss_before:.2f} GB before, {rss_after:.2f} GB after")
        )
    return rows


def naive_query(X: torch.Tensor, alpha: torch.Tensor, l: float, q: torch.Tensor, rows: int = 500):
    """Baseline: the paper's equations written directly (``cdist``, broadcast ``(b, N, n)`` gradient), chunked."""
    out = []
    for s in range(0, q.shape[0], rows):
        qb = q[s:s + rows]
        k = torch.exp(-torch.cdist(qb, X).square() / (2 * l * l))
        phi = k @ alpha
        grad = ((alpha * k).unsqueeze(-1) * (X.unsqueeze(0) - qb.unsqueeze(1))).sum(1) / (l * l)
        d = torch.sqrt(torch.clamp(-2 * l * l * torch.log(phi.clamp_min(1e-300)), min=0))
        dg = -l * l * grad / (phi * d.clamp_min(1e-300)).unsqueeze(-1)
        out.append((phi, d, grad, dg))
    return out


def throughput_rows(quick: bool) -> list[dict]:
    rows = []
    batch = 1000 if quick else 10_000
    sizes = (34, 300) if quick else (34, 3532)
    for N in sizes:
        X = synthetic_manifold(N, 2)
        q = near_manifold_queries(X, batch, 0.3, seed=2)
        for mode in ("paper", "two_scale"):
            gp = ManifoldGP.fit(X, distance=mode)
            for dtype in (F64, torch.float32):
                qd = q.to(dtype)
                t = _median_seconds(lambda: gp.query(qd), 0.01 if quick else 0.5, 1 if quick else 5)
                Xd, ad = (gp.X + gp.center).to(dtype), gp.alpha.to(dtype)
                t_naive = _median_seconds(lambda: naive_query(Xd, ad, gp.lengthscale, qd), 0.01 if quick else 0.5, 1 if quick else 3)
                rows.append(dict(N=N, distance=mode, dtype=str(dtype).replace("torch.", ""), batch=batch,
                                 queries_per_s=batch / t, naive_per_s=batch / t_naive, speedup=t_naive / t))
    return rows


def latency_rows(quick: bool) -> list[dict]:
    rows = []
    planar = planar_samples()
    for mode in ("paper", "two_scale"):
        gp = ManifoldGP.fit(planar, distance=mode, periodic=False)  # the Euclidean kernel (the samples wrap)
        q = planar.q[3] + 0.05
        t = _median_seconds(lambda: gp.query(q), 0.01 if quick else 0.3, 1 if quick else 7)
        rows.append(dict(case=f"planar3 N={gp.num_samples}, {mode}", ms=t * 1e3, paper_ms=IN_TEXT["projection_ms"]))
    return rows


#: issue 28's goals for the small-batch rows (ms): fit, one query at B = 1, one projection at B = 1.
SMALL_BATCH_TARGET_MS = {"fit": 0.10, "query B=1": 0.02, "project B=1": 0.03}


def _pair_seconds(fast, reference, iters: int, repeats: int) -> dict[str, list[float]]:
    """Each callable's mean over ``iters`` calls, ``repeats`` times, the two alternating: per measure (``wall``:
    perf_counter; ``cpu``: this thread's CPU time, which a shared host's other processes inflate less) the
    ``[fast, reference]`` medians over the repeats, and ``spread``: the fast side's CPU interquartile range over
    its median (the run's noise)."""
    fast(), reference()
    wall: list[list[float]] = [[], []]
    cpu: list[list[float]] = [[], []]
    for _ in range(repeats):
        for k, fn in enumerate((fast, reference)):
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(iters):
                fn()
            wall[k].append((time.perf_counter() - t0) / iters)
            cpu[k].append((time.thread_time() - c0) / iters)
    q = statistics.quantiles(cpu[0], n=4) if repeats > 1 else [cpu[0][0]] * 3
    return dict(wall=[statistics.median(w) for w in wall], cpu=[statistics.median(c) for c in cpu],
                spread=[(q[2] - q[0]) / q[1]])


def _panda_samples():
    from torch_manifold import robots
    from torch_manifold.sampling import sample_manifold

    panda = robots.load("panda", kind="pose")
    target = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=F64)  # gripper down
    return sample_manifold(panda, target, step=0.5, periodic=True, seed=0)


def small_batch_rows(quick: bool) -> list[dict]:
    from torch_manifold.projection import project

    rows = []
    iters, repeats = (50, 3) if quick else (200, 41)
    batch = 1000 if quick else 10_000
    for case, samples in (("planar3 Newton beta=0.5", planar_samples()), ("panda pose beta=0.5", _panda_samples())):
        fast, ref = ManifoldGP.fit(samples), ManifoldGP.fit(samples, backend="torch")
        q = (samples.q[3] + 0.05).unsqueeze(0)
        wide = near_manifold_queries(samples.q, batch, 0.3, seed=2)
        ops = {
            "fit": (lambda: ManifoldGP.fit(samples), lambda: ManifoldGP.fit(samples, backend="torch")),
            "query B=1": (lambda: fast.query(q), lambda: ref.query(q)),
            "project B=1": (lambda: project(fast, q, max_steps=1), lambda: project(ref, q, max_steps=1)),
            f"query B={batch}": (lambda: fast.query(wide), lambda: ref.query(wide)),
        }
        for op, (a, b) in ops.items():
            wide_op = op.startswith("query B=") and op != "query B=1"
            t = _pair_seconds(a, b, 2 if wide_op else iters, 5 if wide_op else repeats)
            (wall, ref_wall), (cpu, ref_cpu) = t["wall"], t["cpu"]
            row = dict(case=case, N=fast.num_samples, op=op, compiled_ms=wall * 1e3, torch_ms=ref_wall * 1e3,
                       compiled_cpu_ms=cpu * 1e3, torch_cpu_ms=ref_cpu * 1e3, speedup_cpu=ref_cpu / cpu,
                       cpu_iqr=t["spread"][0], target_ms=SMALL_BATCH_TARGET_MS.get(op),
                       paper_ms=TABLE_II["panda"]["gp_ms"] if op == "fit" else IN_TEXT["projection_ms"])
            if wide_op:  # throughput: the auto backend (torch above COMPILED_MAX_BATCH rows) against the torch one
                row.update(target_ms=None, paper_ms=None, queries_per_s=batch / wall,
                           torch_queries_per_s=batch / ref_wall)
            rows.append(row)
    return rows


def accuracy_rows(quick: bool) -> list[dict]:
    dense = planar_dense_manifold(EVAL_TARGET, 2000 if quick else 20000)
    samples = planar_samples(EVAL_TARGET)
    q = _wrap(near_manifold_queries(dense, 400 if quick else 20000, 0.6, seed=3))
    rows = []
    truths = {False: nearest_distance(q, dense, periodic=False), True: nearest_distance(q, dense, periodic=True)}
    for kernel, kw in (("euclidean", dict(periodic=False)), ("periodic chordal", dict(periodic=True)),
                       ("periodic wrap", dict(periodic=True, periodic_mode="wrap"))):
        truth = truths[kernel != "euclidean"]
        for mode in ("paper", "two_scale"):
            gp = ManifoldGP.fit(samples, distance=mode, **kw)
            err = gp.distance(q) - truth
            row = dict(kernel=kernel, distance=mode, lengthscale=gp.lengthscale, N=gp.num_samples)
            for lo, hi in BANDS:
                sel = (truth >= lo) & (truth < hi)
                row[f"rmse[{lo},{hi})"] = float(err[sel].square().mean().sqrt())
            sel = truth < BANDS[-1][1]
            row["rmse d<0.5"] = float(err[sel].square().mean().sqrt())
            row["paper"] = IN_TEXT["distance_rmse"]
            rows.append(row)
    return rows


SECTIONS = {
    "construction": construction_rows,
    "throughput": throughput_rows,
    "latency": latency_rows,
    "small_batch": small_batch_rows,
    "accuracy": accuracy_rows,
}


def run(quick: bool = True, sections=tuple(SECTIONS), on_table=None) -> list[dict]:
    """All rows, each tagged with its ``table``; ``on_table(rows)`` is called after each section."""
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # torch's "sparse CSR is beta" notice
        for name in sections:
            rows = [dict(table=name, **row) for row in SECTIONS[name](quick)]
            out += rows
            if on_table is not None:
                on_table(rows)
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def table(rows: list[dict]) -> str:
    """Markdown, one table per ``table`` tag."""
    parts = []
    for name in dict.fromkeys(r["table"] for r in rows):
        sel = [r for r in rows if r["table"] == name]
        keys = list(dict.fromkeys(k for r in sel for k in r if k != "table"))
        lines = [f"### {name}", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        lines += ["| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |" for r in sel]
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--sections", default="", help="comma-separated subset of " + ",".join(SECTIONS))
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}", flush=True)
    sections = args.sections.split(",") if args.sections else tuple(SECTIONS)
    run(args.quick, sections, on_table=lambda rows: print(table(rows) + "\n", flush=True))


if __name__ == "__main__":
    main()
