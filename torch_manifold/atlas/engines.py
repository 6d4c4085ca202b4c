"""Who computes the chunks: in this process, a local process pool, or Ray tasks.

Every engine runs :func:`run_chunk` ``(store, spec, index)`` for each missing chunk: the worker computes the chunk
(:func:`~.record.compute_chunk`), opens the store itself and writes the chunk's rows and then its marker
(:func:`~.layout.write_chunk`). The parent only waits and reports progress, so no two workers write the same object
and a worker's memory is bounded by one chunk, whatever the atlas size.

* ``"local"``: ``workers`` None or 1: in this process; ``workers = k > 1``: a ``spawn`` process pool of ``k``
  (each worker one torch thread);
* ``"ray"``: one ``ray.remote`` task per chunk (one CPU each); Ray is started with ``ray.init(address=address)``
  when it is not running yet (``address=None``: a local cluster of ``workers`` CPUs, its workers at normal
  priority, see :data:`NICENESS`), and left running.
"""
from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Callable

from ..errors import ManifoldError
from .layout import open_group, write_chunk
from .record import compute_chunk
from .spec import AtlasSpec

ENGINES = ("local", "ray")
NICENESS = "RAY_worker_niceness"
"""The environment variable of Ray workers' niceness: a local cluster started here gets 0 (the local engine's
priority) unless it is set; Ray's default (15) leaves its workers only the idle CPU of a shared machine."""

Done = Callable[[int, int, float, float], None]
"""Progress callback ``(chunk index, poses, seconds, CPU seconds of the worker's thread)``, called as each chunk's
marker is written."""


def run_chunk(store, spec: AtlasSpec, index: int) -> tuple[int, int, float, int, float]:
    """Compute and write chunk ``index``; ``(index, poses, seconds, peak RSS in bytes, thread CPU seconds)``."""
    t0, c0 = time.perf_counter(), time.thread_time()
    rows = compute_chunk(spec, index)
    write_chunk(open_group(store, mode="r+"), spec, index, rows)
    start, stop = spec.chunk_range(index)
    return (index, (stop - start) * spec.orientations.shape[0], time.perf_counter() - t0, peak_rss(),
            time.thread_time() - c0)


def peak_rss() -> int:
    """Peak resident memory of this process in bytes (0 where ``resource`` is missing)."""
    try:
        import resource
        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024
    except Exception:  # pragma: no cover - not on POSIX
        return 0


def run(engine: str, store, spec: AtlasSpec, chunks: Sequence[int], workers: int | None, address: str | None,
        done: Done) -> list[int]:
    """Run the ``chunks`` with ``engine``; returns each worker's peak RSS (bytes) as reported with its chunks."""
    if engine == "local":
        if workers is None or workers == 1:
            return _in_process(store, spec, chunks, done)
        return _pool(store, spec, chunks, workers, done)
    if engine == "ray":
        return _ray(store, spec, chunks, workers, address, done)
    raise ManifoldError(f"engine must be one of {ENGINES}, got {engine!r}")


def check_workers(workers) -> int | None:
    """``workers`` checked: None or an int >= 1."""
    if workers is None:
        return None
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ManifoldError(f"workers must be None or an int >= 1, got {workers!r}")
    return workers


def _in_process(store, spec, chunks, done: Done) -> list[int]:
    rss = []
    for k in chunks:
        index, poses, seconds, peak, cpu = run_chunk(store, spec, k)
        rss.append(peak)
        done(index, poses, seconds, cpu)
    return rss


def _init_worker() -> None:
    import torch
    torch.set_num_threads(1)


def _pool(store, spec, chunks, workers: int, done: Done) -> list[int]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    rss = []
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker) as pool:
        pending = {pool.submit(run_chunk, store, spec, k) for k in chunks}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                index, poses, seconds, peak, cpu = f.result()
                rss.append(peak)
                done(index, poses, seconds, cpu)
    return rss


def _ray_chunk(store, spec, index):  # the body of the Ray task (wrapped by ray.remote in _ray)
    _init_worker()
    return run_chunk(store, spec, index)


def _ray(store, spec, chunks, workers: int | None, address: str | None, done: Done) -> list[int]:
    try:
        import ray
    except ImportError:
        raise ManifoldError("engine='ray' needs ray: pip install 'torch-manifold[atlas]'") from None
    if not ray.is_initialized():
        options: dict = {"address": address, "include_dashboard": False, "log_to_driver": False}
        if address is None:
            options["num_cpus"] = workers or os.cpu_count() or 1
            os.environ.setdefault(NICENESS, "0")  # Ray's default 15 starves its workers beside busy processes
        ray.init(**options)
    task = ray.remote(num_cpus=1)(_ray_chunk)
    spec_ref = ray.put(spec)
    pending = [task.remote(str(store), spec_ref, k) for k in chunks]
    rss = []
    while pending:
        finished, pending = ray.wait(pending, num_returns=1)
        for ref in finished:
            index, poses, seconds, peak, cpu = ray.get(ref)
            rss.append(peak)
            done(index, poses, seconds, cpu)
    return rss


__all__ = ["ENGINES", "run", "run_chunk", "check_workers", "peak_rss"]
