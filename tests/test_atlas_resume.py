"""Nothing lost: a build killed (SIGKILL) at random moments resumes to the same store; other arguments are refused."""
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zarr")

from _atlas_cases import assert_same_arrays, planar_build, planar_positions, read_arrays  # noqa: E402

from torch_manifold.errors import ManifoldError  # noqa: E402

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted build (one position per chunk), read with zarr alone."""
    store = tmp_path_factory.mktemp("ref") / "ref.zarr"
    planar_build(store, chunk=1)
    return read_arrays(store)


def _done(store: Path) -> int:
    folder = store / "done" / "c"
    return len(os.listdir(folder)) if folder.is_dir() else 0


def _children(store: Path, k: int) -> list[subprocess.Popen]:
    """``k`` child processes that import everything, then build the atlas when a line arrives on their stdin (so
    their slow imports overlap, and a kill lands in the build, not in an import)."""
    code = (f"import sys; sys.path.insert(0, {str(HERE)!r}); from _atlas_cases import planar_build; "
            f"sys.stdin.readline(); planar_build({str(store)!r}, chunk=1)")
    return [subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for _ in range(k)]


def test_sigkill_at_three_random_moments_then_resume_equals_uninterrupted(tmp_path, reference):
    store = tmp_path / "killed.zarr"
    rng = random.Random(7)
    total = planar_positions()[0].shape[0]
    kills = []
    children = _children(store, 3)
    for proc in children:
        before = _done(store)
        assert proc.stdin is not None
        proc.stdin.write(b"go\n")
        proc.stdin.flush()
        deadline = time.monotonic() + 120
        while _done(store) < before + 1 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(rng.uniform(0.0, 0.15))  # a random moment: inside a chunk's writes, between chunks, ...
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert proc.returncode == -signal.SIGKILL, "the child ended before it was killed"
        kills.append(_done(store))
    assert kills[0] >= 1 and kills[1] > kills[0] and kills[2] > kills[1], kills  # each child made progress
    assert kills[-1] < total, f"the build finished before the third kill ({kills}); the test needs more chunks"
    resumed = planar_build(store, chunk=1)  # same arguments: only the missing chunks are computed
    assert resumed.build_report["chunks_computed"] == total - kills[-1]
    assert_same_arrays(read_arrays(store), reference)


def test_resume_of_a_complete_store_computes_nothing(tmp_path, reference):
    store = tmp_path / "a.zarr"
    planar_build(store, chunk=1)
    again = planar_build(store, chunk=1)
    assert again.build_report["chunks_computed"] == 0 and again.complete
    assert_same_arrays(read_arrays(store), reference)


def test_values_independent_of_chunking_workers_and_appends(tmp_path, reference):
    positions = planar_positions()[0]
    pooled = planar_build(tmp_path / "pool.zarr", chunk=5, workers=2)  # a spawn pool, chunks of other sizes
    assert pooled.build_report["chunks_computed"] == 4
    appended = tmp_path / "append.zarr"
    planar_build(appended, chunk=5, positions=positions[:7])                      # 7 positions, then all 16
    grown = planar_build(appended, chunk=5, positions=positions)
    assert grown.build_report["chunks_computed"] == 3                              # chunk 1 (5..9) again, 2, 3
    for store in (tmp_path / "pool.zarr", appended):
        got = read_arrays(store)
        got.pop("done")
        ref = dict(reference)
        ref.pop("done")
        assert_same_arrays(got, ref)


@pytest.mark.parametrize("change, named", [
    (dict(seed=4), "seed"),
    (dict(settings={"step": 0.4}), "settings.step"),
    (dict(chunk=2), "chunk"),
    (dict(positions=planar_positions()[0] + 0.01), "positions_sha256"),
])
def test_other_arguments_are_refused_naming_them(tmp_path, change, named):
    store = tmp_path / "a.zarr"
    positions = planar_positions()[0][:3]
    planar_build(store, chunk=1, positions=positions)
    kwargs = dict(chunk=1, positions=positions)
    kwargs.update(change)
    if named == "positions_sha256":
        kwargs["positions"] = kwargs["positions"][:3]
    with pytest.raises(ManifoldError, match=f"other arguments: .*{named}"):
        planar_build(store, **kwargs)


def test_other_task_and_criteria_are_refused(tmp_path):
    from torch_manifold import PlanarArm, robots
    from torch_manifold.atlas import build_atlas
    from torch_manifold.redundancy import Manipulability
    store = tmp_path / "a.zarr"
    pos = np.array([[0.3, 0.2]])
    task = robots.load("planar3")
    build_atlas(task, pos, None, store, settings=dict(n_guesses=4, max_components=1))
    with pytest.raises(ManifoldError, match="task.repr"):
        build_atlas(PlanarArm([0.3, 0.25, 0.25]), pos, None, store, settings=dict(n_guesses=4, max_components=1))
    with pytest.raises(ManifoldError, match="criteria.manipulability"):
        build_atlas(task, pos, None, store, criteria=[Manipulability(task)],
                    settings=dict(n_guesses=4, max_components=1))


class _Crash(RuntimeError):
    pass


def test_crash_inside_a_chunk_write_then_resume_equals_uninterrupted(tmp_path, reference, monkeypatch):
    """A deterministic complement of the SIGKILL test: chunk 5 dies while its rows are being written (after some
    arrays were); the resume must compute it again (its marker was never written)."""
    from torch_manifold.atlas import engines

    class Poison:  # zarr converts it while the chunk's other arrays are being written
        shape = (1, 1, 16, 3)

        def __array__(self, *args, **kwargs):
            raise _Crash("killed while writing chunk 5")

    class Rows(dict):
        def __getitem__(self, name):
            return Poison() if name == "spread" else dict.__getitem__(self, name)

    real = engines.compute_chunk
    monkeypatch.setattr(engines, "compute_chunk", lambda spec, k: Rows(real(spec, k)) if k == 5 else real(spec, k))
    store = tmp_path / "crashed.zarr"
    with pytest.raises(_Crash):
        planar_build(store, chunk=1)
    monkeypatch.setattr(engines, "compute_chunk", real)
    resumed = planar_build(store, chunk=1)
    assert resumed.build_report["chunks_computed"] == planar_positions()[0].shape[0] - 5
    assert_same_arrays(read_arrays(store), reference)
