"""The compiled helpers built without reference counting (:func:`torch_manifold.jit.leaf`) against their contract.

A leaf hands back no array: an array it returned would carry a reference nobody counted, which its caller frees
(the process aborts, or memory is freed under a live array). Both checks run in a fresh process with an empty numba
cache, so every leaf is compiled there and its signatures can be read (a cached caller loads without them): the
return type of every compiled leaf holds no array, and numba's allocation counts balance over repeated traversals,
random IK and collision queries (nothing leaks, nothing is freed twice). The samples themselves are held to the
plain numpy loops by the compiled-walk, compiled-solve and compiled-clearance tests.
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest

from torch_manifold.jit import numba_available

pytestmark = pytest.mark.skipif(not numba_available(), reason="numba not installed or switched off")

_SCRIPT = textwrap.dedent("""
    import gc, json, torch
    import torch_manifold as tm
    from numba.core import types
    from numba.core.options import DefaultOptions
    from numba.core.runtime import rtsys
    from torch_manifold import robots
    from torch_manifold.collision import Box, CollisionModel, Sphere
    from torch_manifold.jit import LEAVES

    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    planar = torch.tensor([0.3, 0.4], dtype=torch.float64)
    panda = robots.load("panda", kind="pose")
    pose = panda(torch.tensor([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.78], dtype=torch.float64))
    model = CollisionModel.from_task(robots.load("panda"), obstacles=[
        Sphere([0.45, 0.1, 0.5], 0.1), Box([0.5, 0.0, 0.3], [0.15, 0.15, 0.15])])
    q_free = torch.linspace(-1.0, 1.0, 70, dtype=torch.float64).reshape(10, 7)

    def work():
        tm.sample_manifold(arm, planar, step=0.1, seed=0)
        tm.sample_manifold(arm, planar, method="zigzag", step=0.3, seed=0)
        tm.sample_manifold(panda, pose, step=0.5, periodic=True, seed=0)
        tm.sample_manifold(panda, pose, step=0.5, seed=0)  # the Panda's joint limits enforced
        tm.random_ik_samples(panda, pose, 20, seed=1, periodic=True)
        tm.random_ik_samples(arm, planar, 20, seed=1)
        model.smooth_distance_and_gradient(q_free, smooth=0.01)

    def outstanding():
        gc.collect()
        s = rtsys.get_allocation_stats()
        return [s.alloc - s.free, s.mi_alloc - s.mi_free]

    def arrays_in(t):
        if isinstance(t, types.Array):
            return True
        return isinstance(t, types.BaseTuple) and any(arrays_in(x) for x in t.types)

    work()
    before = outstanding()
    for _ in range(3):
        work()
    after = outstanding()
    leaves = {}
    for d in LEAVES:
        for sig in d.nopython_signatures:
            leaves.setdefault(d.py_func.__qualname__, []).append(
                [str(sig.return_type), arrays_in(sig.return_type), d.targetoptions.get("_nrt", True)])
    print(json.dumps({"before": before, "after": after, "leaves": leaves,
                      "offered": hasattr(DefaultOptions, "_nrt")}))
""")

_WITHOUT_OPTION = textwrap.dedent("""
    import json, torch
    from numba.core.options import DefaultOptions
    del DefaultOptions._nrt  # a numba without the option: leaves are plain njit functions
    import torch_manifold as tm
    from torch_manifold.jit import LEAVES

    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    s = tm.random_ik_samples(arm, torch.tensor([0.3, 0.4], dtype=torch.float64), 20, seed=1)  # the solver's leaves
    flags = {d.targetoptions.get("_nrt", True) for d in LEAVES if d.nopython_signatures}
    print(json.dumps({"q": s.q.tolist(), "flags": sorted(flags)}))
""")


_HOT = {"walk_steps", "walker_step", "correct_row", "closure_row", "store_row", "iterate_rows", "evaluate",
        "step_row", "damped_row", "_lu_solve", "bordered_null_row", "rotation_log", "copy_into",
        "_frames", "_world_rows", "_soft", "_joint_gradient"}


class _Run:
    """A script started in a fresh process with an empty numba cache (``folder/cache``), its output in files of
    ``folder``; :meth:`result` waits for its last JSON line. Both of this module's compiles start together, so on two
    cores they overlap instead of queueing."""

    def __init__(self, script: str, folder, **env: str) -> None:
        self.out, self.err = open(folder / "out", "w+"), open(folder / "err", "w+")  # noqa: SIM115 (open while the process runs)
        self.proc = subprocess.Popen([sys.executable, "-c", script], stdout=self.out, stderr=self.err, text=True,
                                     env=dict(os.environ, NUMBA_CACHE_DIR=str(folder / "cache"), **env))

    def result(self) -> dict:
        try:
            self.proc.wait(timeout=600)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise
        self.out.seek(0), self.err.seek(0)
        assert self.proc.returncode == 0, self.err.read()[-3000:]
        return json.loads(self.out.read().strip().splitlines()[-1])

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.out.close(), self.err.close()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    started = {"leaves": _Run(_SCRIPT, tmp_path_factory.mktemp("leaves"), NUMBA_NRT_STATS="1"),
               "without": _Run(_WITHOUT_OPTION, tmp_path_factory.mktemp("without"))}
    yield started
    for run in started.values():
        run.close()


@pytest.fixture(scope="module")
def report(runs):
    return runs["leaves"].result()


def test_no_compiled_leaf_returns_an_array(report):
    leaves = report["leaves"]
    assert _HOT <= set(leaves), f"not compiled by the workload: {_HOT - set(leaves)}"
    bad = {name: sigs for name, sigs in leaves.items() if any(returns_array for _, returns_array, _ in sigs)}
    assert not bad


def test_leaves_are_built_without_reference_counting_where_numba_offers_it(report):
    flags = {nrt for sigs in report["leaves"].values() for _, _, nrt in sigs}
    assert flags == ({False} if report["offered"] else {True})


def test_numbas_allocation_counts_balance_over_repeated_runs(report):
    assert report["after"] == report["before"]




def test_without_numbas_option_the_leaves_count_references_and_give_the_same_samples(runs):
    """The fallback for a numba without ``_nrt`` (numba is required as ``>= 0.59``, unbounded): the same leaves built
    as plain njit functions solve to the same configurations."""
    import torch

    import torch_manifold as tm

    got = runs["without"].result()
    assert got["flags"] == [True]  # compiled, with reference counting
    arm = tm.PlanarArm((0.3, 0.25, 0.2))
    here = tm.random_ik_samples(arm, torch.tensor([0.3, 0.4], dtype=torch.float64), 20, seed=1)
    assert torch.equal(torch.tensor(got["q"], dtype=torch.float64), here.q)
